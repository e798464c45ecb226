#include "simulation/simulation_commands.h"

#include <cstdio>
#include <filesystem>
#include <memory>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/log.h"
#include "core/options.h"
#include "core/progress.h"
#include "database/stages.h"
#include "datasets/capture.h"
#include "simulation/path_sim.h"
#include "simulation/synth.h"
#include "simulation/texture.h"
#include "simulation/texture_sheet.h"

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

// The flags of the ground and camera that `mgps synth` and `mgps simulate-path` share.
void AddGroundFlags(ArgParser* p, SynthOptions* o) {
  p->Add("texture", &o->texture, "texture family of the ground");
  p->Add("photo", &o->photo, "use this photograph as the ground instead of a texture");
  p->Add("photo-mm-per-px", &o->photo_mm_per_px, "ground mm per photo pixel");
  p->Add("seed", &o->seed, "seed of the ground (sessions of one seed share the ground)");
  p->Add("width", &o->width, "frame width, px");
  p->Add("height", &o->height, "frame height, px");
  p->Add("mm-per-px", &o->mm_per_px, "ground mm per pixel at the nominal height");
  p->Add("supersample", &o->supersample, "anti-aliasing samples per pixel side");
}

}  // namespace

int SynthCommand(int argc, const char* const* argv) {
  SynthStageOptions stage;
  SynthOptions& o = stage.synth;
  std::string area = "1.0x1.0";
  bool all_effects = true;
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
  p.AddRequired("out", &stage.out, "output capture folder");
  p.Add("force", &stage.force, "write into an --out that already holds a capture (frames.csv), replacing it");
  AddGroundFlags(&p, &o);
  p.Add("area", &area, "mapped area WIDTHxHEIGHT in metres");
  p.Add("session", &o.session, "database or test");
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
    for (const HardDayOptions::Switch& s : HardDayOptions::Switches())
      if (!p.WasSet(s.flag)) h.*s.on = true;
  }
  ParseArea(area, &o.area_width_m, &o.area_height_m);
  if (!all_effects) {
    o.effects.distortion = o.effects.vignetting = o.effects.exposure = false;
    o.effects.noise = o.effects.motion_blur = o.effects.defocus = false;
  }
  if (!stage.Check()) throw UsageError("synth: invalid options (see message above)");
  LogHeading("synth " + (o.photo.empty() ? o.texture : "photo " + o.photo) + " " + o.session +
             " session, " + area + " m, seed " + std::to_string(o.seed));
  const SynthStageSummary s = RunSynthStage(stage, ConsoleProgress());
  LogSummary("synth: wrote " + std::to_string(s.frames) + " frames (" + std::to_string(s.width) + "x" +
             std::to_string(s.height) + ") to " + stage.out + " in " + FormatDuration(s.seconds) + " (" +
             FormatFixed(s.frames / std::max(s.seconds, 1e-9), 2) + " frames/s)");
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

int SimulatePathCommand(int argc, const char* const* argv) {
  PathSimOptions o;
  bool hard_day = false;
  ArgParser p("mgps simulate-path --out DIR [--path figure-eight|lawn-mower|WAYPOINTS.csv] [options]",
              "Simulates a differential-drive robot that follows a path on mgps fixes (docs/tracking.md).\n"
              "It builds a map of a synthetic ground around the path (a database sweep, its features and\n"
              "a database from the truth poses, in DIR/map; reused when built with the same ground), then\n"
              "drives the path twice with the same wheel slip and encoder noise: once steering by pure\n"
              "pursuit on the fused estimate (each camera frame is rendered from the ground on another\n"
              "day, optionally a hard day, and tracked with the odometry's motion as the prediction; a fix\n"
              "replaces the estimate, the odometry dead-reckons between fixes and while lost), and once on\n"
              "the wheel odometry alone. Writes DIR/truth.csv, fused.csv (per step: time, pose, frame,\n"
              "mode), odometry.csv (the odometry-only run: dead reckoning and truth), cross_track.csv (the\n"
              "true robot's cross-track error over time, both runs), summary.json, summary.txt and\n"
              "paths.png (the paths over the ground and the error over time). Ground mm: x right, y down.\n"
              "--path takes figure-eight or lawn-mower (generated, --length-m long) or a CSV with columns\n"
              "x_mm,y_mm, waypoints at least half a frame diagonal plus --margin-mm from 0,0.");
  p.AddRequired("out", &o.out, "output folder");
  p.Add("path", &o.path, "figure-eight, lawn-mower, or a waypoint CSV (columns x_mm,y_mm)");
  p.Add("length-m", &o.length_m, "length of a generated path, m");
  p.Add("radius-mm", &o.figure_eight_radius_mm, "figure-eight: radius of its two circles, mm");
  p.Add("row-length-mm", &o.row_length_mm, "lawn-mower: row length, mm");
  p.Add("row-spacing-mm", &o.row_spacing_mm, "lawn-mower: distance between rows (half-circle turns), mm");
  p.Add("margin-mm", &o.margin_mm, "mapped ground beyond half a frame diagonal around the path, mm");
  AddGroundFlags(&p, &o.ground);
  p.Add("hard-day", &hard_day, "the robot's frames on a hard day (every condition of mgps synth --hard-day)");
  p.Add("hard-day-run-frames", &o.hard_day_run_frames, "hard day: the camera height changes every N frames");
  p.Add("camera-rate-hz", &o.camera_rate_hz, "camera frames per second");
  p.Add("control-steps", &o.control_steps_per_frame, "odometry and steering steps per camera frame");
  p.Add("speed-mm-s", &o.pursuit.speed_mm_s, "forward speed, mm/s");
  p.Add("lookahead-mm", &o.pursuit.lookahead_mm, "pure pursuit look-ahead along the path, mm");
  p.Add("max-turn-rate", &o.pursuit.max_turn_rate, "largest turn rate, rad/s");
  p.Add("wheel-base-mm", &o.drive.wheel_base_mm, "distance between the wheels, mm");
  p.Add("slip-noise", &o.drive.slip_noise, "true wheel slip per step, relative std (unseen by the encoders)");
  p.Add("left-scale-error", &o.odometry.left_scale_error, "left encoder reads (1 + this) x its travel (0.02 = 2 %)");
  p.Add("right-scale-error", &o.odometry.right_scale_error, "right encoder reads (1 + this) x its travel");
  p.Add("heading-bias", &o.odometry.heading_bias_rad_per_m, "odometry heading bias, rad per metre driven");
  p.Add("encoder-noise", &o.odometry.noise, "encoder noise per step, relative std");
  p.Add("noise-seed", &o.seed, "seed of the slip, encoder noise and camera noise");
  AddTrackFlags(&p, &o.tracking);
  p.Add("map", &o.map_dir, "folder of the map (empty = DIR/map); runs on one ground can share it");
  p.Add("reuse-map", &o.reuse_map, "reuse the map when its map.txt matches the ground and camera (else rebuild)");
  p.Add("plot-mm-per-px", &o.plot_mm_per_px, "ground mm per pixel of paths.png");
  p.Add("threads", &o.threads, "threads for the map and the rendering (0 = all)");
  if (!p.Parse(argc, argv)) return 0;
  if (hard_day) o.ground.test.hard.EnableAll();
  if (!o.Check()) throw UsageError("simulate-path: invalid options (see message above)");
  LogHeading("simulate-path " + o.path + " over " + (o.ground.photo.empty() ? o.ground.texture : "photo " + o.ground.photo) +
             (hard_day ? " (hard day)" : ""));
  const PathSimSummary s = RunPathSimStage(o, ConsoleProgress());
  LogInfo("map: " + std::to_string(s.map_frames) + " frames over " + FormatFixed(s.area_width_mm / 1000, 2) + " x " +
          FormatFixed(s.area_height_mm / 1000, 2) + " m, " + (s.map_reused ? "reused" : "built") + " in " +
          FormatDuration(s.map_seconds) + "; both runs in " + FormatDuration(s.drive_seconds));
  LogSummary("simulate-path: " + FormatFixed(s.path_length_mm / 1000, 2) + " m, " + std::to_string(s.frames) +
             " frames (" + std::to_string(s.tracked) + " tracked, " + std::to_string(s.global) + " global, " +
             std::to_string(s.lost) + " lost); cross-track RMS " + FormatFixed(s.fused.rms_mm, 2) + " mm (max " +
             FormatFixed(s.fused.max_mm, 2) + ") on fixes vs " + FormatFixed(s.odometry_only.rms_mm, 1) +
             " mm (max " + FormatFixed(s.odometry_only.max_mm, 1) + ") on odometry alone -> " + o.out);
  return 0;
}

}  // namespace mgps
