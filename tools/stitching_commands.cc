#include "tools/commands.h"

#include <algorithm>
#include <cstdio>
#include <string>

#include "core/error.h"
#include "core/log.h"
#include "core/options.h"
#include "datasets/work_dir.h"
#include "stitching/ate.h"
#include "stitching/link.h"
#include "stitching/georef.h"
#include "stitching/mosaic.h"
#include "stitching/optimize_stage.h"
#include "tools/command.h"

namespace mgps {
namespace {

void AddBundleFlags(ArgParser* p, BundleOptions* o) {
  p->Add("estimate-scale", &o->estimate_scale, "estimate a relative scale per frame (camera height)");
  p->Add("scale-prior", &o->scale_prior, "prior on log(scale) = 0, fraction of the data's stiffness");
  p->Add("loss", &o->loss, "robust loss: cauchy, huber or none");
  p->Add("loss-scale", &o->loss_scale, "robust loss scale, px");
  p->Add("max-pair-rms", &o->max_pair_rms, "pairs above this RMS after a solve may be rejected, px");
  p->Add("rejection-rounds", &o->rejection_rounds, "pair rejection rounds at most");
  p->Add("max-iterations", &o->max_iterations, "Ceres iterations per solve at most");
  p->Add("function-tolerance", &o->function_tolerance, "Ceres function tolerance");
  p->Add("threads", &o->threads, "Ceres threads (0 = all)");
}

}  // namespace

int OptimizeCommand(int argc, const char* const* argv) {
  OptimizeStageOptions o;
  ArgParser p("mgps optimize --capture CAPTURE_DIR --work WORK_DIR [--regions N --region R] [options]",
              "Region-wise bundle optimization (Ceres, one residual per inlier correspondence,\n"
              "robust loss, SPARSE_NORMAL_CHOLESKY). The capture is cut into --regions regions by\n"
              "sweeps; --region R optimizes one of them (one job each, make -j), -1 all in turn.\n"
              "Writes WORK_DIR/regions/R.poses (+ .csv).");
  AddCaptureWorkFlags(&p, &o);
  p.Add("regions", &o.regions.regions, "number of regions");
  p.Add("overlap-sweeps", &o.regions.overlap_sweeps, "sweeps shared with each neighbouring region");
  p.Add("region", &o.region, "region to optimize (-1 = all)");
  p.Add("use-loops", &o.use_loops, "use the loop-closure pairs");
  AddBundleFlags(&p, &o.bundle);
  if (!ParseStageFlags(&p, argc, argv, o, "optimize")) return 0;
  LogHeading("optimize " + (o.region < 0 ? std::string("all regions") : "region " + std::to_string(o.region)) +
             " of " + std::to_string(o.regions.regions) + ", " + o.capture);
  for (const RegionSolve& s : RunOptimizeStage(o).regions) {
    if (s.poses.poses.empty()) {
      LogWarning("optimize: region " + std::to_string(s.poses.region) + " is empty");
      continue;
    }
    if (s.bundle.num_parts > 1)
      LogWarning("optimize: region " + std::to_string(s.poses.region) + " falls apart into " +
                 std::to_string(s.bundle.num_parts) + " parts");
    LogSummary("optimize: region " + std::to_string(s.poses.region) + ": " +
               std::to_string(s.poses.poses.size()) + " frames, " + std::to_string(s.pairs) + " pairs (" +
               std::to_string(s.bundle.num_rejected) + " rejected), " + std::to_string(s.bundle.residuals) +
               " residuals, " + std::to_string(s.bundle.iterations) + " iterations, cost " +
               FormatFixed(s.bundle.initial_cost, 1) + " -> " + FormatFixed(s.bundle.final_cost, 1) + ", " +
               FormatDuration(s.bundle.solve_seconds) + " (" +
               FormatFixed(s.poses.poses.size() / std::max(s.bundle.solve_seconds, 1e-9), 1) + " frames/s) -> " +
               WorkDir(o.work).RegionPoses(s.poses.region));
  }
  return 0;
}

int LinkCommand(int argc, const char* const* argv) {
  LinkStageOptions o;
  ArgParser p("mgps link --capture CAPTURE_DIR --work WORK_DIR --regions N [options]",
              "Links the optimized regions into global maps (map_from_region per region from\n"
              "shared frames and crossing matches) and writes WORK_DIR/poses.csv\n"
              "(index,x,y,theta,component,region,residual) and a Micro-GPS WORK_DIR/database.txt\n"
              "of the largest map. With ground truth in the capture, prints the ATE.");
  AddCaptureWorkFlags(&p, &o);
  p.Add("regions", &o.regions, "number of regions given to mgps optimize");
  p.Add("use-loops", &o.use_loops, "use the loop-closure pairs for crossing links and residuals");
  p.Add("tum", &o.link.tum, "also write map 0 as a TUM trajectory (WORK_DIR/poses.tum, for evo)");
  AddBundleFlags(&p, &o.link.bundle);
  if (!ParseStageFlags(&p, argc, argv, o, "link")) return 0;
  LogHeading("link " + std::to_string(o.regions) + " regions of " + o.capture);
  const LinkStageSummary r = RunLinkStage(o);
  if (r.map_sizes.size() > 1) {
    std::string sizes;
    for (size_t m = 0; m < r.map_sizes.size(); ++m) sizes += (m ? ", " : "") + std::to_string(r.map_sizes[m]);
    LogWarning("link: the match graph falls apart into " + std::to_string(r.map_sizes.size()) +
               " maps (frames: " + sizes + "); each is its own map (component column)");
  }
  if (!r.unposed.empty())
    LogWarning("link: " + std::to_string(r.unposed.size()) + " frames have no pose: " +
               std::to_string(r.unposed_few_keypoints) + " with too few keypoints (no texture), " +
               std::to_string(r.unposed_blurred) + " blurred, " +
               std::to_string(r.unposed.size() - r.unposed_few_keypoints - r.unposed_blurred) +
               " with no overlap found (the # lines of poses.csv name each; mgps mosaic draws them)");
  const std::string ate = !r.has_truth ? std::string()
                                        : ", map 0 ATE rmse " + FormatFixed(r.ate.rmse_px, 3) + " px max " +
                                              FormatFixed(r.ate.max_px, 3) + " px (" +
                                              FormatFixed(r.ate.rmse_px * r.mm_per_px, 3) + " mm rmse)";
  LogSummary("link: " + std::to_string(r.poses.size()) + " frames in " + std::to_string(r.map_sizes.size()) +
             " maps from " + std::to_string(r.pieces.size()) + " region pieces, " + std::to_string(r.links) +
             " links, " + FormatDuration(r.seconds) + ate + " -> " + WorkDir(o.work).Poses());
  return 0;
}

int MosaicCommand(int argc, const char* const* argv) {
  MosaicStageOptions stage;
  MosaicOptions& o = stage.mosaic;
  ArgParser p("mgps mosaic --capture CAPTURE_DIR --work WORK_DIR [options]",
              "Renders map --map of WORK_DIR/poses.csv as a tiled, multi-resolution BigTIFF\n"
              "(WORK_DIR/mosaic/mosaic.tif, reduced levels as TIFF reduced-image directories) and a\n"
              "PNG preview (WORK_DIR/mosaic/preview.png), tile by tile with bilinear sampling and\n"
              "feather blending; memory stays bounded by --cache-frames whatever the area. Each\n"
              "frame's values are corrected by a flat field (vignetting, estimated from the frames)\n"
              "and a gain per frame (from the overlaps), so the mosaic shows no frame grid. With a\n"
              "WORK_DIR/geo_anchor.txt (mgps georef), map 0's TIFF gets a world file (mosaic.tfw, UTM\n"
              "metres) and mosaic.prj beside it.\n"
              "As a job array (docs/scale.md): --chunks K --chunk k renders a band of every level's\n"
              "rows of tiles (level l: band (k + l) mod K of K) into\n"
              "WORK_DIR/mosaic/parts/tiles-k-of-K.tiles (the compensation estimated once, in\n"
              "mosaic/parts/photometry.bin); then --chunks K --merge assembles the K parts into the\n"
              "files above, with the whole run's pixels.");
  AddCaptureWorkFlags(&p, &stage);
  p.Add("map", &o.map, "map (component) to render");
  p.Add("tile", &o.tile, "TIFF tile size, px");
  p.Add("levels", &o.levels, "pyramid levels (0 = until one tile)");
  p.Add("tiff", &o.tiff, "write the BigTIFF");
  p.Add("preview-scale", &o.preview.scale, "preview px per map px (0 = none)");
  p.Add("preview-max-side", &o.preview.max_side, "largest preview side, px");
  p.Add("feather-px", &o.feather_px, "blending ramp at frame borders, px");
  p.Add("margin-px", &o.margin_px, "border around the footprints, px");
  p.Add("cache-frames", &o.cache_frames, "decoded frames kept at once");
  p.Add("outlines", &o.preview.outlines, "preview: draw frame outlines");
  p.Add("path", &o.preview.path, "preview: draw the path");
  p.Add("loop-edges", &o.preview.loop_edges, "preview: draw loop-closure edges coloured by residual");
  p.Add("unposed", &o.preview.unposed, "preview: draw frames without a pose (red, where their neighbours suggest)");
  p.Add("flat-field", &o.photometry.flat_field, "estimate and remove the flat field (vignetting)");
  p.Add("flat-degree", &o.photometry.flat_degree, "degree of the flat field's 2-D polynomial (0-6)");
  p.Add("gains", &o.photometry.gains, "estimate a gain per frame from the overlaps");
  p.Add("threads", &o.threads, "threads (0 = all)");
  p.Add("chunks", &stage.parts.chunks, "cut the TIFF's rows of tiles into this many parts (0 = no parts)");
  p.Add("chunk", &stage.parts.chunk, "with --chunks: the part to render, 0 .. chunks - 1");
  p.Add("merge", &stage.merge, "with --chunks: assemble the parts into the mosaic's files");
  if (!ParseStageFlags(&p, argc, argv, stage, "mosaic")) return 0;
  const bool one_part = !stage.parts.whole() && !stage.merge;
  LogHeading("mosaic of map " + std::to_string(o.map) + " of " + stage.capture +
             (one_part ? " (part " + ChunkName(stage.parts.chunks, stage.parts.chunk) + ")"
                       : stage.merge ? " (merging " + std::to_string(stage.parts.chunks) + " parts)" : std::string()));
  const MosaicStageSummary s = RunMosaicStage(stage, ConsoleProgress());
  const std::string compensation =
      stage.parts.whole() ? std::string()
                          : std::string(s.photometry_reused ? "; compensation read from "
                                                            : "; compensation estimated, written to ") +
                                WorkDir(stage.work).MosaicPhotometry();
  if (one_part) {
    LogSummary("mosaic: part " + ChunkName(stage.parts.chunks, stage.parts.chunk) + ": " + std::to_string(s.tiles) +
               " tiles of " + std::to_string(s.levels) + " levels of the " + std::to_string(s.width) + "x" +
               std::to_string(s.height) + " px mosaic, " + FormatDuration(s.seconds) + compensation + " -> " +
               WorkDir(stage.work).MosaicPart(stage.parts.chunks, stage.parts.chunk));
    return 0;
  }
  if (stage.merge) LogSummary("mosaic: tiles from " + std::to_string(stage.parts.chunks) + " parts" + compensation);
  LogSummary("mosaic: " + std::to_string(s.frames) + " frames -> " + std::to_string(s.width) + "x" +
             std::to_string(s.height) + " px, " + std::to_string(s.levels) + " levels, " +
             std::to_string(s.tiles) + " tiles, preview " + std::to_string(s.preview_width) + "x" +
             std::to_string(s.preview_height) + ", " + FormatDuration(s.seconds) + " (" +
             FormatFixed(double(s.width) * s.height / 1e6 / std::max(s.seconds, 1e-9), 2) +
             " Mpx/s), at most " + std::to_string(s.peak_cached_frames) + " frames in memory -> " + stage.work +
             "/mosaic/");
  const Photometry& ph = s.photometry;
  if (!ph.flat.empty() || !ph.gain.empty()) {
    double lo = 1, hi = 1;
    for (double g : ph.gain) lo = std::min(lo, g), hi = std::max(hi, g);
    LogSummary("mosaic: compensation: flat field " +
               (ph.flat.empty() ? std::string("off") : "corner/centre " + FormatFixed(ph.corner_ratio, 3)) +
               ", gains " + (ph.gain.empty() ? std::string("off") : FormatFixed(lo, 3) + "-" + FormatFixed(hi, 3)) +
               "; overlap RMS " + FormatFixed(ph.overlap_rms_before, 2) + " -> " + FormatFixed(ph.overlap_rms_after, 2) +
               " levels over " + std::to_string(ph.pairs) + " overlapping pairs");
  }
  if (!s.utm_zone.empty())
    LogSummary("mosaic: georeferenced by " + WorkDir(stage.work).GeoAnchor() +
               ": mosaic.tfw and mosaic.prj (UTM zone " + s.utm_zone + ", WGS 84) beside mosaic.tif");
  return 0;
}

int GeorefCommand(int argc, const char* const* argv) {
  GeorefStageOptions o;
  ArgParser p("mgps georef --capture CAPTURE_DIR --work WORK_DIR --points POINTS.csv",
              "Anchors map 0 of WORK_DIR/poses.csv on the globe from ground control points: a CSV\n"
              "with columns x_px, y_px (the mark's map pixel), latitude_deg, longitude_deg and\n"
              "optionally height_m, two or more marks. Fits the map's azimuth and origin (the scale\n"
              "is the camera's mm_per_px) and writes WORK_DIR/geo_anchor.txt; build-db then\n"
              "records it and locate reports latitude, longitude and heading.");
  AddCaptureWorkFlags(&p, &o);
  p.AddRequired("points", &o.points, "control points CSV");
  if (!ParseStageFlags(&p, argc, argv, o, "georef")) return 0;
  LogHeading("georef of map 0 of " + o.work);
  const GeorefStageSummary fit = RunGeorefStage(o);
  LogSummary("georef: " + std::to_string(fit.residual_m.size()) + " points, anchor " +
             FormatFixed(fit.anchor.latitude_deg, 8) + ", " + FormatFixed(fit.anchor.longitude_deg, 8) + ", azimuth " +
             FormatFixed(fit.anchor.azimuth_deg, 3) + " deg; residual RMS " + FormatFixed(fit.rms_m * 1000, 1) +
             " mm, max " + FormatFixed(fit.max_m * 1000, 1) + " mm; a free fit's scale is " +
             FormatFixed(fit.free_scale_ratio, 4) + " of mm_per_px -> " + WorkDir(o.work).GeoAnchor());
  if (std::abs(fit.free_scale_ratio - 1) > 0.01)
    LogWarning("georef: the control points disagree with the camera's mm_per_px by " +
               FormatFixed(100 * (fit.free_scale_ratio - 1), 2) + " % (a wrong mark, or the wrong mm_per_px)");
  return 0;
}

}  // namespace mgps
