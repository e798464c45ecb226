#include "datasets/datasets_commands.h"

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/log.h"
#include "core/options.h"
#include "core/progress.h"
#include "datasets/capture.h"
#include "datasets/microgps.h"
#include "datasets/synth.h"
#include "datasets/texture.h"
#include "datasets/texture_sheet.h"

namespace mgps {
namespace fs = std::filesystem;

namespace {

// "1.0x2.5" -> (1.0, 2.5)
void ParseArea(const std::string& text, double* w, double* h) {
  const size_t x = text.find_first_of("xX");
  char* end = nullptr;
  if (x == std::string::npos) throw UsageError("--area: expected WIDTHxHEIGHT in metres, got '" + text + "'");
  const std::string a = text.substr(0, x), b = text.substr(x + 1);
  *w = std::strtod(a.c_str(), &end);
  if (a.empty() || *end) throw UsageError("--area: bad width '" + a + "'");
  *h = std::strtod(b.c_str(), &end);
  if (b.empty() || *end) throw UsageError("--area: bad height '" + b + "'");
}

}  // namespace

int SynthCommand(int argc, const char* const* argv) {
  SynthOptions o;
  std::string out, area = "1.0x1.0";
  bool all_effects = true, force = false;
  std::string families;
  for (TextureFamily f : AllTextureFamilies()) families += (families.empty() ? "" : ", ") + TextureFamilyName(f);
  ArgParser p("mgps synth --texture NAME --area WxH --seed N --out CAPTURE_DIR [options]",
              "Generates a synthetic capture folder (images, capture.json, frames.csv with exact\n"
              "ground truth) over procedural ground. --session database (default) writes the\n"
              "zig-zag mapping sweep; --session test writes a test session of the SAME ground\n"
              "(same --texture/--area/--seed) on another day: a different path crossing the\n"
              "sweeps with any heading, other exposure and gamma, wear and leaves. Each session\n"
              "goes to its own --out folder, e.g. data/asphalt/database and data/asphalt/test.\n"
              "Textures: " + families + ".");
  p.AddRequired("out", &out, "output capture folder");
  p.Add("force", &force, "write into an --out that already holds a capture (frames.csv), replacing it");
  p.Add("texture", &o.texture, "texture family");
  p.Add("photo", &o.photo, "use this photograph as the ground instead of a texture");
  p.Add("photo-mm-per-px", &o.photo_mm_per_px, "ground mm per photo pixel");
  p.Add("area", &area, "mapped area WIDTHxHEIGHT in metres");
  p.Add("seed", &o.seed, "seed of the ground (sessions of one seed share the ground)");
  p.Add("session", &o.session, "database or test");
  p.Add("width", &o.width, "frame width, px");
  p.Add("height", &o.height, "frame height, px");
  p.Add("mm-per-px", &o.mm_per_px, "ground mm per pixel at the nominal height");
  p.Add("camera-height-mm", &o.camera_height_mm, "nominal camera height, mm");
  p.Add("overlap-along", &o.overlap_along, "fraction of a frame shared with the next along a sweep");
  p.Add("overlap-across", &o.overlap_across, "fraction of a frame shared between sweeps");
  p.Add("heading-jitter-deg", &o.heading_jitter_deg, "heading noise, degrees (std)");
  p.Add("position-jitter-mm", &o.position_jitter_mm, "position noise, mm (std)");
  p.Add("height-jitter", &o.height_jitter, "camera height (scale) noise, relative std");
  p.Add("speed-mm-s", &o.speed_mm_s, "cart speed, mm/s (timestamps)");
  // Faults of a mapping sweep (database sessions).
  p.Add("gaps", &o.faults.gaps, "database session: runs of frames left out of the sweep");
  p.Add("gap-frames", &o.faults.gap_frames, "database session: frames per gap");
  p.Add("blank-frames", &o.faults.blank_frames, "database session: frames replaced by flat grey and noise");
  p.Add("backwards-sweeps", &o.faults.backwards_sweeps,
        "database session: the first N return sweeps driven backwards (camera not turned round)");
  p.Add("smooth-patch-mm", &o.faults.smooth_patch_mm,
        "database session: diameter of a disc of smooth ground, mm (0 = none)");
  p.Add("smooth-contrast", &o.faults.smooth_contrast, "database session: texture contrast left in the smooth patch");
  p.Add("supersample", &o.supersample, "anti-aliasing samples per pixel side");
  p.Add("image-format", &o.image_format, "png, pgm or tif");
  p.Add("threads", &o.threads, "rendering threads (0 = all)");
  p.Add("effects", &all_effects, "camera effects on (--no-effects switches all off)");
  p.Add("distortion", &o.effects.distortion, "lens distortion");
  p.Add("k1", &o.effects.k1, "radial distortion k1");
  p.Add("k2", &o.effects.k2, "radial distortion k2");
  p.Add("vignetting", &o.effects.vignetting, "ring-light vignetting");
  p.Add("vignetting-strength", &o.effects.vignetting_strength, "brightness lost in the corners");
  p.Add("exposure", &o.effects.exposure, "per-frame exposure drift");
  p.Add("exposure-jitter", &o.effects.exposure_jitter, "exposure drift, relative std");
  p.Add("noise", &o.effects.noise, "sensor noise");
  p.Add("read-noise", &o.effects.read_noise, "read noise, 8-bit levels (std)");
  p.Add("shot-noise", &o.effects.shot_noise, "shot noise at full scale, levels (std)");
  p.Add("motion-blur", &o.effects.motion_blur, "motion blur along the motion");
  p.Add("motion-blur-px", &o.effects.motion_blur_px, "motion blur length, px");
  p.Add("defocus", &o.effects.defocus, "defocus blur");
  p.Add("defocus-sigma-px", &o.effects.defocus_sigma_px, "defocus Gaussian sigma, px");
  p.Add("test-frames", &o.test.frames, "test session: number of frames");
  p.Add("test-step-mm", &o.test.step_mm, "test session: distance between frames, mm");
  p.Add("test-exposure", &o.test.exposure, "test session: exposure gain");
  p.Add("test-gamma", &o.test.gamma, "test session: gamma");
  p.Add("wear", &o.test.wear, "test session: new scratches and dirt");
  p.Add("scratches-per-m2", &o.test.wear_options.scratches_per_m2, "test session: new scratches per m^2");
  p.Add("dirt-per-m2", &o.test.wear_options.dirt_per_m2, "test session: dirt stains per m^2");
  p.Add("occluded-fraction", &o.test.occluded_fraction, "test session: mean frame fraction under leaves");
  p.Add("leaf-length-mm", &o.test.leaf_length_mm, "test session: leaf length, mm");
  // A hard day (test sessions): every condition below; --hard-day switches on those not given.
  HardDayOptions& h = o.test.hard;
  bool hard_day = false;
  p.Add("hard-day", &hard_day, "test session: switch every hard-day condition below on (a --no-X keeps X off)");
  p.Add("run-height", &h.run_height, "hard day: camera height per straight run (1 +- range) and per-frame jitter");
  p.Add("run-height-range", &h.run_height_range, "hard day: half range of the per-run height scale");
  p.Add("frame-height-jitter-min", &h.frame_height_jitter_min, "hard day: per-frame height jitter std, lowest (relative)");
  p.Add("frame-height-jitter-max", &h.frame_height_jitter_max, "hard day: per-frame height jitter std, highest (relative)");
  p.Add("tilt", &h.tilt, "hard day: tilted camera in true perspective (mounting tilt + rocking)");
  p.Add("tilt-mount-deg", &h.tilt_mount_deg, "hard day: largest mounting tilt (fixed per session), degrees");
  p.Add("tilt-rock-deg", &h.tilt_rock_deg, "hard day: largest rocking tilt per frame, degrees");
  p.Add("cart-light", &h.cart_light, "hard day: off-centre cart light falloff, random per frame");
  p.Add("cart-light-min", &h.cart_light_min, "hard day: cart light: least brightness lost at the farthest corner");
  p.Add("cart-light-max", &h.cart_light_max, "hard day: cart light: most brightness lost at the farthest corner");
  p.Add("cart-light-offset", &h.cart_light_offset, "hard day: cart light: largest centre offset, half-diagonals");
  p.Add("sun", &h.sun, "hard day: linear sun gradient across the frame, random direction");
  p.Add("sun-min", &h.sun_min, "hard day: sun gradient: least brightness difference end to end");
  p.Add("sun-max", &h.sun_max, "hard day: sun gradient: most brightness difference end to end");
  p.Add("shadows", &h.shadows, "hard day: soft-edged shadows (half-plane or blob)");
  p.Add("shadow-probability", &h.shadow_probability, "hard day: fraction of frames with a shadow");
  p.Add("shadow-min", &h.shadow_min, "hard day: least darkening in a shadow");
  p.Add("shadow-max", &h.shadow_max, "hard day: most darkening in a shadow");
  p.Add("frame-gain", &h.frame_gain, "hard day: per-frame gain");
  p.Add("frame-gain-min", &h.frame_gain_min, "hard day: lowest per-frame gain");
  p.Add("frame-gain-max", &h.frame_gain_max, "hard day: highest per-frame gain");
  p.Add("frame-gamma", &h.frame_gamma, "hard day: per-frame gamma (times --test-gamma)");
  p.Add("frame-gamma-min", &h.frame_gamma_min, "hard day: lowest per-frame gamma");
  p.Add("frame-gamma-max", &h.frame_gamma_max, "hard day: highest per-frame gamma");
  p.Add("frame-noise", &h.frame_noise, "hard day: per-frame read noise (replaces --read-noise)");
  p.Add("frame-noise-min", &h.frame_noise_min, "hard day: lowest read noise, 8-bit levels (std)");
  p.Add("frame-noise-max", &h.frame_noise_max, "hard day: highest read noise, 8-bit levels (std)");
  p.Add("frame-motion-blur", &h.frame_motion_blur, "hard day: motion blur bursts along the motion");
  p.Add("frame-motion-blur-probability", &h.frame_motion_blur_probability, "hard day: fraction of frames blurred");
  p.Add("frame-motion-blur-min-px", &h.frame_motion_blur_min_px, "hard day: shortest burst blur, px");
  p.Add("frame-motion-blur-max-px", &h.frame_motion_blur_max_px, "hard day: longest burst blur, px");
  p.Add("frame-defocus", &h.frame_defocus, "hard day: defocused frames (disc kernel)");
  p.Add("frame-defocus-probability", &h.frame_defocus_probability, "hard day: fraction of frames defocused");
  p.Add("frame-defocus-min-px", &h.frame_defocus_min_px, "hard day: smallest defocus disc radius, px");
  p.Add("frame-defocus-max-px", &h.frame_defocus_max_px, "hard day: largest defocus disc radius, px");
  p.Add("jpeg", &h.jpeg, "hard day: JPEG compression artefacts (the file stays --image-format)");
  p.Add("jpeg-probability", &h.jpeg_probability, "hard day: fraction of frames through JPEG");
  p.Add("jpeg-quality-min", &h.jpeg_quality_min, "hard day: lowest JPEG quality");
  p.Add("jpeg-quality-max", &h.jpeg_quality_max, "hard day: highest JPEG quality");
  p.Add("occluders", &h.occluders, "hard day: per-frame dirt and leaves in image space");
  p.Add("occluder-probability", &h.occluder_probability, "hard day: fraction of frames with occluders");
  p.Add("occluder-min", &h.occluder_min, "hard day: least frame fraction covered by occluders");
  p.Add("occluder-max", &h.occluder_max, "hard day: most frame fraction covered by occluders");
  if (!p.Parse(argc, argv)) return 0;
  if (hard_day) {
    // The preset: every condition on, unless its own flag was given.
    HardDayOptions all = h;
    all.EnableAll();
    using Switch = bool HardDayOptions::*;
    const std::pair<const char*, Switch> switches[] = {
        {"run-height", &HardDayOptions::run_height},
        {"tilt", &HardDayOptions::tilt},
        {"cart-light", &HardDayOptions::cart_light},
        {"sun", &HardDayOptions::sun},
        {"shadows", &HardDayOptions::shadows},
        {"frame-gain", &HardDayOptions::frame_gain},
        {"frame-gamma", &HardDayOptions::frame_gamma},
        {"frame-noise", &HardDayOptions::frame_noise},
        {"frame-motion-blur", &HardDayOptions::frame_motion_blur},
        {"frame-defocus", &HardDayOptions::frame_defocus},
        {"jpeg", &HardDayOptions::jpeg},
        {"occluders", &HardDayOptions::occluders}};
    for (const auto& [name, field] : switches)
      if (!p.WasSet(name)) h.*field = all.*field;
  }
  ParseArea(area, &o.area_width_m, &o.area_height_m);
  if (!all_effects) {
    o.effects.distortion = o.effects.vignetting = o.effects.exposure = false;
    o.effects.noise = o.effects.motion_blur = o.effects.defocus = false;
  }
  if (!o.Check()) throw UsageError("synth: invalid options (see message above)");
  RefuseOutputIsInput(out, {o.photo}, "synth");
  if (HoldsCapture(out)) {
    if (!force)
      throw UsageError("synth: " + out + " already holds a capture (frames.csv); give --force to replace it, "
                       "or another --out");
    // The old index first: a synth killed halfway leaves no capture rather than old frames.csv
    // rows over new images.
    for (const std::string& f : CaptureIndexFiles(out))
      if (fs::is_regular_file(f)) fs::remove(f);
  }
  LogHeading("synth " + (o.photo.empty() ? o.texture : "photo " + o.photo) + " " + o.session +
             " session, " + area + " m, seed " + std::to_string(o.seed));
  const size_t n = PlanSession(o).size();
  Progress progress("frames", n);
  const Capture c = GenerateCapture(o, out, progress.Callback());
  progress.Finish();
  const double s = progress.elapsed_seconds();
  LogSummary("synth: wrote " + std::to_string(c.frames.size()) + " frames (" +
             std::to_string(o.width) + "x" + std::to_string(o.height) + ") to " + out + " in " +
             FormatDuration(s) + " (" + FormatFixed(c.frames.size() / std::max(s, 1e-9), 2) + " frames/s)");
  return 0;
}

int ImportMicroGpsCommand(int argc, const char* const* argv) {
  ImportMicroGpsOptions o;
  ArgParser p("mgps import-microgps --microgps DATASET_DIR --out CAPTURE_DIR [options]",
              "Converts a public Micro-GPS dataset (database.txt, *.test) into a capture folder.\n"
              "Database poses become the frames' poses (truth_source microgps-database); with\n"
              "--test-list the frames of that .test list are imported as a test session.");
  p.AddRequired("microgps", &o.root, "Micro-GPS dataset root");
  p.AddRequired("out", &o.out, "output capture folder");
  p.Add("test-list", &o.test_list, "a .test list (relative to the root) to import instead");
  p.Add("mm-per-px", &o.mm_per_px, "ground mm per pixel");
  p.Add("texture", &o.texture, "texture name to record");
  p.Add("link-images", &o.link_images, "hard-link images instead of copying");
  if (!p.Parse(argc, argv)) return 0;
  if (!o.Check()) throw UsageError("import-microgps: invalid options");
  RefuseOutputIsInput(o.out, {o.root, (fs::path(o.root) / "database.txt").string()}, "import-microgps");
  const Capture c = ImportMicroGps(o);
  LogSummary("import-microgps: " + std::to_string(c.frames.size()) + " frames -> " + o.out);
  return 0;
}

int ExportMicroGpsCommand(int argc, const char* const* argv) {
  ExportMicroGpsOptions o;
  ArgParser p("mgps export-microgps --capture CAPTURE_DIR --out DATASET_DIR [options]",
              "Writes a capture in the public Micro-GPS layout: database.txt with database/\n"
              "images (poses from the capture's truth or --poses), and with --test-capture a\n"
              "sequence folder and its .test list.");
  p.AddRequired("capture", &o.capture, "database capture folder");
  p.AddRequired("out", &o.out, "output dataset root");
  p.Add("poses", &o.poses_csv, "poses.csv (index,x,y,theta) to use instead of the truth");
  p.Add("test-capture", &o.test_capture, "test session capture to export as a .test list");
  if (!p.Parse(argc, argv)) return 0;
  if (!o.Check()) throw UsageError("export-microgps: invalid options");
  std::vector<std::string> inputs = CaptureIndexFiles(o.capture);
  for (const std::string& f : CaptureIndexFiles(o.test_capture)) inputs.push_back(f);
  inputs.push_back(o.poses_csv);
  RefuseOutputIsInput(o.out, inputs, "export-microgps");
  ExportMicroGps(o);
  LogSummary("export-microgps: wrote " + o.out);
  return 0;
}

int TexturesCommand(int argc, const char* const* argv) {
  std::string out = "textures.png";
  uint64_t seed = 7;
  int tile = 400;
  double mm_per_px = 0.16;
  ArgParser p("mgps textures --out FILE.png [options]",
              "Renders a contact sheet with a patch of every texture family.");
  p.Add("out", &out, "output PNG");
  p.Add("seed", &seed, "texture seed");
  p.Add("tile", &tile, "patch size, px");
  p.Add("mm-per-px", &mm_per_px, "ground mm per pixel");
  if (!p.Parse(argc, argv)) return 0;
  if (tile < 16) throw UsageError("--tile must be >= 16");
  WriteImage(out, RenderContactSheet(seed, tile, mm_per_px));
  LogSummary("textures: wrote " + out);
  return 0;
}

}  // namespace mgps
