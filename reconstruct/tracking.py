"""Camera poses from the RGB-D frames themselves: Open3D's odometry, registration and pose graph.

``estimate_trajectory(frames, TrackingConfig())`` tracks a sequence whose layout has no poses (or
whose poses are not trusted) and returns a :class:`~reconstruct.trajectory.Trajectory`;
``Pipeline`` runs it before the survey with ``PipelineConfig(tracking=TrackingConfig())``, and
``sc-reconstruct --poses estimate``. The names in double backquotes below are fields of
:class:`~reconstruct.tracking_config.TrackingConfig`.

1. **Pairs.** Each frame is registered to the last tracked one. Candidates: Open3D's multi-scale
   tensor RGB-D odometry (hybrid: depth and intensity) from a constant-velocity guess, which
   converges only within a few centimetres and degrees; and ORB keypoints (scikit-image) with
   depth, matched between the two frames and fitted by RANSAC, which hold across fast turns. When
   the keypoints give nothing and dense odometry fits poorly (``accept_fitness``: the share of the
   frame's points with a counterpart) or jumps (beyond ``max_step_m`` or ``max_step_deg``), the
   pair is also registered globally (FPFH features and RANSAC). Each candidate is refined by
   coloured ICP against the merged clouds of the last ``model_frames`` tracked frames
   (frame-to-model). The plausible one with the best score is kept (at least ``min_fitness``): its
   fitness, less ``prior_weight`` per metre of departure from the predicted step, plus
   ``feature_weight`` times the share of matched keypoints it agrees with. That last term is what
   keeps a frame that sees little but a floor or a wall, along which ICP slides to a better
   geometric fit, where the floor's texture puts it. The registration kept is refined by coloured
   ICP between the two frames' clouds at ``fine_voxel_size``, checked by the keypoints again.
   The frame is also registered so, from the chained estimate, to the frames ``span_edges``
   before it (span edges).
2. **Re-localisation.** A frame that does not register is tried against the ``relocalise``
   tracked frames before that one; a frame that none of them takes is dropped and noted in the
   folded per-frame warnings. When more than ``max_lost_share`` of the frames are lost, tracking
   has failed and :class:`~reconstruct.runtime.errors.InputError` says so (exit 2), rather than a
   smeared mesh being fused.
3. **Loop closures.** Every ``keyframe_every``-th tracked frame is a keyframe; each is registered
   (ICP from the current estimate and from its keypoints' fit) to earlier keyframes whose cameras
   stand within ``loop_radius_m`` and ``loop_angle_deg`` of it, skipping the ``loop_skip``
   keyframes just before; registrations with a fitness of at least ``min_loop_fitness``, whose
   matched keypoints agree (``min_loop_agreement``), are refined at ``fine_voxel_size`` as the
   pairs are, and join the pose graph as uncertain edges beside the certain ones of step 1.
4. **Pose graph.** Open3D's global optimisation (Levenberg-Marquardt with line processes, which
   prune the uncertain edges that disagree) bends the trajectory so that revisited places meet;
   the span edges average each pair's error with its neighbours'.

Conventions: the trajectory's poses are camera-to-world, metres (:mod:`reconstruct.types`). The
world frame is that of the first tracked frame's given pose where the layout has poses, else the
first tracked camera's own frame (OpenCV axes: x right, y down, z forward).
"""
from __future__ import annotations

import logging
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from reconstruct.frame_warnings import FrameWarnings, note
from reconstruct.runtime.errors import InputError, SettingError
from reconstruct.tracking_config import ODOMETRY_METHODS, TrackingConfig
from reconstruct.trajectory import Trajectory
from reconstruct.trajectory_metrics import rigid_transforms, rotation_angle_deg
from reconstruct.types import RGBDFrame

log = logging.getLogger(__name__)

LOST = "could not be tracked (too little overlap or structure with the frames before it); dropped"
NO_DEPTH = "too little valid depth to track; dropped"


@dataclass(eq=False)
class _Tracked:
    """A frame as the tracker keeps it."""

    position: int  #: in the input sequence
    name: str
    cloud: object  #: open3d.geometry.PointCloud, downsampled, with normals
    image: object | None = None  #: open3d.t.geometry.RGBDImage (the last frames only)
    features: object | None = None  #: FPFH, computed when a global registration needs it
    fine: object | None = None  #: the cloud at ``fine_voxel_size`` (the last frames and the keyframes)
    keypoints: np.ndarray | None = None  #: (N, 3) ORB keypoints' points, camera frame, metres
    descriptors: np.ndarray | None = None  #: (N, 256) their binary descriptors
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))  #: camera-to-world, current estimate
    #: (index of the tracked frame it was registered to, transform onto it, information matrix)
    edge: tuple | None = None


class _Tracker:
    """The registrations of :func:`estimate_trajectory`, with its Open3D objects."""

    def __init__(self, config: TrackingConfig, intrinsics):
        import open3d as o3d

        self.o3d, self.config = o3d, config
        self.reg = o3d.pipelines.registration
        odometry = o3d.t.pipelines.odometry
        self.odometry = odometry
        self.method = getattr(odometry.Method, ODOMETRY_METHODS[config.odometry])
        self.criteria = [odometry.OdometryConvergenceCriteria(n) for n in config.odometry_iterations]
        self.k = o3d.core.Tensor(intrinsics.matrix)
        self.distance = config.correspondence_voxels * config.voxel_size
        self.stride = config.pixel_stride or max(1, round(intrinsics.width / config.cloud_width))
        self.counts = {"odometry": 0, "features": 0, "global": 0, "relocalised": 0, "loops_tried": 0, "span": 0}

    def prepare(self, frame: RGBDFrame, position: int) -> _Tracked | None:
        """The frame's downsampled cloud (camera frame) and RGBD image; None with too little depth."""
        o3d, cfg = self.o3d, self.config
        depth = np.where(frame.depth <= cfg.max_depth, frame.depth, 0).astype(np.float32)
        tdepth = o3d.t.geometry.Image(o3d.core.Tensor(depth))
        color = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(frame.color, np.float32) / 255.0))
        image = o3d.t.geometry.RGBDImage(color, tdepth)
        points = o3d.t.geometry.PointCloud.create_from_rgbd_image(
            image, self.k, depth_scale=1.0, depth_max=cfg.max_depth, stride=self.stride)
        cloud = self._cloud(points, cfg.voxel_size)
        if len(cloud.points) < cfg.min_points:
            return None
        tracked = _Tracked(position, frame.name, cloud, image)
        if cfg.fine_voxel_size:  # every pixel: the coarse cloud's stride is too sparse for it
            tracked.fine = self._cloud(o3d.t.geometry.PointCloud.create_from_rgbd_image(
                image, self.k, depth_scale=1.0, depth_max=cfg.max_depth), cfg.fine_voxel_size)
        if cfg.features:
            tracked.keypoints, tracked.descriptors = self.keypoints(frame, depth)
        return tracked

    def _cloud(self, points, voxel_size: float):
        """A frame's points (tensor cloud, camera frame) downsampled to ``voxel_size``, with normals
        turned towards the camera."""
        cfg = self.config
        cloud = points.to_legacy().voxel_down_sample(voxel_size)
        if not len(cloud.points):
            return cloud
        cloud.estimate_normals(self.o3d.geometry.KDTreeSearchParamHybrid(
            radius=cfg.normal_radius_voxels * voxel_size, max_nn=cfg.normal_neighbours))
        cloud.orient_normals_towards_camera_location(np.zeros(3))
        return cloud

    def refine(self, source: _Tracked, target: _Tracked, transform: np.ndarray, matches) -> np.ndarray:
        """``transform`` (source onto target) refined by coloured ICP between the two frames' clouds
        at ``fine_voxel_size``; kept where it fits (``min_fitness``) and passes a check, else
        ``transform`` as it is. The check: where the frames' keypoints match, it keeps at least
        ``fine_agreement`` of their agreement with ``transform``; elsewhere the fine clouds fit
        it better than ``transform``. At that scale the colour term can pull a view
        of flat-coloured faces centimetres astray."""
        cfg = self.config
        fine = cfg.fine_voxel_size
        if not fine or source.fine is None or target.fine is None:
            return transform
        agreed = self.agreement(matches, transform)
        reg = self.reg
        reach = cfg.correspondence_voxels * fine
        try:
            result = reg.registration_colored_icp(source.fine, target.fine, reach, transform,
                                                  reg.TransformationEstimationForColoredICP(),
                                                  reg.ICPConvergenceCriteria(max_iteration=cfg.fine_iterations))
        except RuntimeError:  # too few correspondences for the colour term
            return transform
        refined = np.asarray(result.transformation)
        if result.fitness < cfg.min_fitness or not self.plausible(np.linalg.inv(transform) @ refined):
            return transform
        if matches is not None:
            keep = self.agreement(matches, refined) >= cfg.fine_agreement * agreed
        else:  # too few keypoints to check it: the fine clouds must fit it better than before
            keep = result.fitness > reg.evaluate_registration(source.fine, target.fine, reach, transform).fitness
        return refined if keep else transform

    def keypoints(self, frame: RGBDFrame, depth: np.ndarray):
        """ORB keypoints of the frame's colour image with valid depth: ((N, 3) points in the camera
        frame, (N, 256) descriptors); empty arrays where the image has too little texture."""
        from skimage.color import rgb2gray
        from skimage.feature import ORB

        cfg = self.config
        f = self.stride  # the image binned as the point cloud is sampled (``cloud_width``)
        gray = rgb2gray(np.asarray(frame.color))
        h, w = gray.shape[0] // f * f, gray.shape[1] // f * f
        gray = gray[:h, :w].reshape(h // f, f, w // f, f).mean((1, 3))
        orb = ORB(n_keypoints=cfg.features, fast_threshold=cfg.orb_fast_threshold, n_scales=cfg.orb_scales)
        try:
            orb.detect_and_extract(gray)
        except RuntimeError:  # too few corners for ORB
            return np.zeros((0, 3)), np.zeros((0, 256), bool)
        rows, cols = np.clip(np.round(orb.keypoints * f + (f - 1) / 2).astype(int), 1, [h - 2, w - 2]).T
        z = depth[rows, cols].astype(np.float64)
        near = np.stack([depth[rows + i, cols + j] for i in (-1, 0, 1) for j in (-1, 0, 1)])
        # on a surface, not on a depth edge (where a keypoint's depth is the one side's or a flying pixel's)
        ok = (z > 0) & (near.min(0) > 0) & (near.max(0) - near.min(0) < cfg.keypoint_edge_depth * z)
        k = self.k.numpy()
        u, v, z = cols[ok], rows[ok], z[ok]
        points = np.stack([(u - k[0, 2]) * z / k[0, 0], (v - k[1, 2]) * z / k[1, 1], z], 1)
        return points, orb.descriptors[ok]

    def matches(self, source: _Tracked, target: _Tracked):
        """Matched keypoints of ``source`` and ``target`` ((M, 3) each, their camera frames), mutual
        nearest descriptors passing the ratio test (``match_ratio``); None with fewer than
        ``min_matches``."""
        from skimage.feature import match_descriptors

        cfg = self.config
        if source.descriptors is None or target.descriptors is None or \
                min(len(source.descriptors), len(target.descriptors)) < cfg.min_matches:
            return None
        pairs = match_descriptors(source.descriptors, target.descriptors, cross_check=True, max_ratio=cfg.match_ratio)
        if len(pairs) < cfg.min_matches:
            return None
        return source.keypoints[pairs[:, 0]], target.keypoints[pairs[:, 1]]

    def feature_candidate(self, matches, seed: int) -> np.ndarray | None:
        """The rigid transform of the matched keypoints (RANSAC over ``feature_ransac_trials``
        triples, then a least-squares fit to its inliers), None when fewer than ``min_matches``
        agree with it."""
        a, b = matches
        d = self.config.feature_distance
        rng = np.random.default_rng(seed)
        picks = np.stack([rng.choice(len(a), 3, replace=False) for _ in range(self.config.feature_ransac_trials)])
        transforms = rigid_transforms(a[picks], b[picks])
        moved = np.einsum("tij,nj->tni", transforms[:, :3, :3], a) + transforms[:, None, :3, 3]
        inliers = np.linalg.norm(moved - b, axis=2) < d
        best = inliers[inliers.sum(1).argmax()]
        if best.sum() < self.config.min_matches:
            return None
        transform = rigid_transforms(a[best][None], b[best][None])[0]
        return transform if self.agreement(matches, transform) * len(a) >= self.config.min_matches else None

    def agreement(self, matches, transform: np.ndarray) -> float:
        """The share of the matched keypoints that ``transform`` (source onto target) brings within
        ``feature_distance`` of their counterparts (0 without matches)."""
        if matches is None:
            return 0.0
        a, b = matches
        moved = a @ transform[:3, :3].T + transform[:3, 3]
        return float(np.mean(np.linalg.norm(moved - b, axis=1) < self.config.feature_distance))

    def _features(self, t: _Tracked):
        if t.features is None:
            cfg = self.config
            t.features = self.reg.compute_fpfh_feature(t.cloud, self.o3d.geometry.KDTreeSearchParamHybrid(
                radius=cfg.fpfh_radius_voxels * cfg.voxel_size, max_nn=cfg.fpfh_neighbours))
        return t.features

    def icp(self, source: _Tracked, target: _Tracked, init: np.ndarray, distance: float | None = None):
        """ICP (``TrackingConfig.icp``; point-to-plane where the colour term lacks correspondences)
        of ``source`` onto ``target`` from ``init``: (transform, fitness)."""
        d = self.distance if distance is None else distance
        criteria = self.reg.ICPConvergenceCriteria(max_iteration=self.config.icp_iterations)
        if self.config.icp == "colored":
            try:
                result = self.reg.registration_colored_icp(source.cloud, target.cloud, d, init,
                                                           self.reg.TransformationEstimationForColoredICP(), criteria)
                return np.asarray(result.transformation), float(result.fitness)
            except RuntimeError:  # too few correspondences for the colour term
                pass
        result = self.reg.registration_icp(source.cloud, target.cloud, d, init,
                                           self.reg.TransformationEstimationPointToPlane(), criteria)
        return np.asarray(result.transformation), float(result.fitness)

    def fitness(self, source: _Tracked, target: _Tracked, transform: np.ndarray) -> float:
        """The share of ``source``'s points within reach of ``target``'s at ``transform``, without moving it."""
        return float(self.reg.evaluate_registration(source.cloud, target.cloud, self.distance, transform).fitness)

    def dense(self, source: _Tracked, target: _Tracked, init: np.ndarray) -> np.ndarray:
        """Open3D's multi-scale RGB-D odometry from ``init``: the transform (``init`` where it fails)."""
        if source.image is not None and target.image is not None:
            try:
                result = self.odometry.rgbd_odometry_multi_scale(
                    source.image, target.image, self.k, self.o3d.core.Tensor(init), 1.0, self.config.max_depth,
                    self.criteria, self.method)
                return result.transformation.numpy()
            except RuntimeError:  # "singular 6x6 linear system": too little structure or overlap
                pass
        return init

    def global_(self, source: _Tracked, target: _Tracked, seed: int) -> np.ndarray:
        """FPFH + RANSAC (Open3D's global registration): the transform."""
        reg, d, cfg = self.reg, self.distance, self.config
        self.o3d.utility.random.seed(seed)
        result = reg.registration_ransac_based_on_feature_matching(
            source.cloud, target.cloud, self._features(source), self._features(target), cfg.global_mutual_filter, d,
            reg.TransformationEstimationPointToPoint(False), cfg.global_ransac_n,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(cfg.global_edge_length),
             reg.CorrespondenceCheckerBasedOnDistance(d)],
            reg.RANSACConvergenceCriteria(cfg.global_iterations, cfg.global_confidence))
        return np.asarray(result.transformation)

    def plausible(self, step: np.ndarray) -> bool:
        cfg = self.config
        return np.linalg.norm(step[:3, 3]) <= cfg.max_step_m and rotation_angle_deg(step[:3, :3]) <= cfg.max_step_deg

    def register(self, source: _Tracked, target: _Tracked, guess: np.ndarray, seed: int,
                 model: _Tracked | None = None):
        """``source`` onto ``target``: dense odometry from ``guess``, the keypoints' fit and, where
        the keypoints give nothing and odometry does not fit well (``accept_fitness``) and
        plausibly, global registration; each candidate refined by ICP against ``model`` (the last
        frames merged, world frame; ``target`` itself without one), and the one that scores best
        (fitness, less ``prior_weight`` per metre from ``guess``, plus ``feature_weight`` times its
        keypoint agreement) kept and refined (:meth:`refine`). Returns (transform onto ``target``,
        how: 'odometry', 'features' or 'global') or None when none fits (``min_fitness``) plausibly."""
        cfg = self.config
        dense = self.dense(source, target, guess)
        candidates = [(dense, "odometry")]
        matches = self.matches(source, target) if cfg.features else None
        featured = self.feature_candidate(matches, seed) if matches is not None else None
        if featured is not None:
            candidates.append((featured, "features"))
        if featured is None and (self.fitness(source, target, dense) < cfg.accept_fitness or not self.plausible(dense)):
            candidates.append((self.global_(source, target, seed), "global"))
        best = None
        for transform, how in candidates:
            if model is None:
                refined, fitness = self.icp(source, target, transform)
            else:
                pose, fitness = self.icp(source, model, target.pose @ transform)
                refined = np.linalg.inv(target.pose) @ pose
            tried = [(refined, fitness)]
            if how == "features" and \
                    self.agreement(matches, refined) < cfg.slide_agreement * self.agreement(matches, transform):
                # ICP slid along a floor or a wall, away from the keypoints: their own fit stays a candidate
                tried.append((transform, self.fitness(source, model or target,
                                                      transform if model is None else target.pose @ transform)))
            for result, fit in tried:
                score = (fit - cfg.prior_weight * float(np.linalg.norm((np.linalg.inv(guess) @ result)[:3, 3]))
                         + cfg.feature_weight * self.agreement(matches, result))
                if fit >= cfg.min_fitness and self.plausible(result) and (best is None or score > best[1]):
                    best = (result, score, how)
        return None if best is None else (self.refine(source, target, best[0], matches), best[2])

    def loop(self, source: _Tracked, target: _Tracked, guess: np.ndarray, seed: int) -> np.ndarray | None:
        """A loop closure of keyframe ``source`` onto the earlier keyframe ``target``: ICP (at
        ``loop_coarse_reach`` times the reach, then at it) from ``guess`` (the current estimate)
        and, where their keypoints match, from the feature candidate; the one with the best fitness
        and keypoint agreement, refined at ``fine_voxel_size`` (:meth:`refine`), or None when it
        fits less than ``min_loop_fitness`` or its keypoints disagree (``min_loop_agreement``)."""
        cfg = self.config
        matches = self.matches(source, target) if cfg.features else None
        inits = [guess]
        featured = self.feature_candidate(matches, seed) if matches is not None else None
        if featured is not None:
            inits.append(featured)
        best = None
        for init in inits:
            transform, _ = self.icp(source, target, init, cfg.loop_coarse_reach * self.distance)
            transform, fitness = self.icp(source, target, transform)
            agree = self.agreement(matches, transform)
            score = fitness + cfg.feature_weight * agree
            if fitness >= cfg.min_loop_fitness and (matches is None or agree >= cfg.min_loop_agreement) \
                    and (best is None or score > best[1]):
                best = (transform, score)
        return None if best is None else self.refine(source, target, best[0], matches)

    def information(self, source: _Tracked, target: _Tracked, transform: np.ndarray) -> np.ndarray:
        return np.asarray(self.reg.get_information_matrix_from_point_clouds(
            source.cloud, target.cloud, self.distance, transform))


def estimate_trajectory(frames: Sequence[RGBDFrame], config: TrackingConfig | None = None,
                        warnings: FrameWarnings | None = None, progress: bool = False,
                        anchor: np.ndarray | None = None) -> Trajectory:
    """Camera poses of ``frames`` from their colour and depth alone (the module docstring's steps).

    ``anchor``: the first tracked frame's camera-to-world (default: identity, or its given pose
    when ``frames`` come from a layout with poses). Frames that cannot be tracked are noted in
    ``warnings`` (or logged) and left out of the trajectory; raises :class:`InputError` when more
    than ``config.max_lost_share`` of the frames with depth are lost."""
    import time

    from tqdm import tqdm

    cfg = config or TrackingConfig()
    if len(frames) == 0:
        raise InputError("no frames to track")
    intrinsics = getattr(frames, "intrinsics", None) or frames[0].intrinsics
    tracker = _Tracker(cfg, intrinsics)
    start = time.perf_counter()
    tracked: list[_Tracked] = []
    dropped: list[str] = []
    no_depth = 0
    velocity = np.eye(4)
    spans = []
    for position, frame in enumerate(tqdm(frames, desc="poses", total=len(frames), file=sys.stderr,
                                          unit="frame", leave=False, disable=not progress, dynamic_ncols=True)):
        if frame.intrinsics != intrinsics:
            raise InputError(f"{frame.name}: its intrinsics differ from the first frame's; tracking needs one camera")
        current = tracker.prepare(frame, position)
        if current is None:
            no_depth += 1
            dropped.append(frame.name)
            note(warnings, log, NO_DEPTH, frame.name)
            continue
        if not tracked:
            current.pose = np.eye(4)
            tracked.append(current)
            continue
        found = _track(tracker, current, tracked, velocity, position)
        if found is None:
            dropped.append(frame.name)
            note(warnings, log, LOST, frame.name)
            current.image = None
            continue
        target, transform = found
        current.pose = tracked[target].pose @ transform
        if target == len(tracked) - 1:
            velocity = transform
        tracked[-1].image = None  # dense odometry only needs the last frame's image
        current.edge = (target, transform, tracker.information(current, tracked[target], transform))
        if cfg.optimise:
            spans += _span_edges(tracker, current, tracked, target)
        tracked.append(current)
        _release(tracked, cfg)
    with_depth = len(frames) - no_depth
    lost = len(dropped) - no_depth
    if not tracked or lost > cfg.max_lost_share * with_depth:
        raise SettingError(f"{_where(frames)}tracking failed: {lost} of {with_depth} frames with depth could not be "
                           f"tracked (more than {cfg.max_lost_share:.0%}); the camera moves too fast between frames, "
                           f"or the frames see too little structure (try a smaller {{}}, or give the poses)", "stride")
    seconds_tracking = time.perf_counter() - start
    loops = _close_loops(tracker, tracked) if cfg.optimise else []
    poses = np.stack([t.pose for t in tracked])
    if cfg.optimise and len(tracked) > 1:
        poses = _optimise(tracker, tracked, loops, spans)
    if anchor is None:
        anchor = _given_anchor(frames, tracked[0].position)
    poses = np.asarray(anchor, np.float64) @ np.linalg.inv(poses[0]) @ poses
    poses[:, 3] = [0, 0, 0, 1]
    stats = {"odometry_pairs": tracker.counts["odometry"], "feature_pairs": tracker.counts["features"],
             "global_pairs": tracker.counts["global"],
             "relocalised": tracker.counts["relocalised"], "lost": lost, "no_depth": no_depth,
             "loops_tried": tracker.counts["loops_tried"], "loop_closures": len(loops),
             "span_edges": tracker.counts["span"],
             "seconds": round(time.perf_counter() - start, 3), "seconds_tracking": round(seconds_tracking, 3)}
    log.info("poses: %d of %d frames tracked (%d by odometry, %d by keypoints, %d globally, %d re-localised), "
             "%d loop closures, %.1f s", len(tracked), len(frames), stats["odometry_pairs"], stats["feature_pairs"],
             stats["global_pairs"], stats["relocalised"],
             len(loops), stats["seconds"])
    return Trajectory(tuple(t.name for t in tracked), poses, np.array([t.position for t in tracked]), "estimate",
                      tuple(dropped), stats)


def _track(tracker: _Tracker, current: _Tracked, tracked: list[_Tracked], velocity: np.ndarray, seed: int):
    """(index in ``tracked``, transform) registering ``current`` to the last tracked frame, else
    to the few before it (re-localisation); None when none takes it."""
    model = _model(tracker, tracked)
    for target in range(len(tracked) - 1, max(-1, len(tracked) - 2 - tracker.config.relocalise), -1):
        guess = velocity if target == len(tracked) - 1 else np.linalg.inv(tracked[target].pose) @ tracked[-1].pose
        found = tracker.register(current, tracked[target], guess, seed, model)
        if found is not None:
            tracker.counts["relocalised" if target < len(tracked) - 1 else found[1]] += 1
            return target, found[0]
    return None


def _span_edges(tracker: _Tracker, current: _Tracked, tracked: list[_Tracked], target: int):
    """Edges (source index, target index, transform, information) from ``current``, about to join
    ``tracked`` after ``tracked[target]``, to the frames ``span_edges`` before it: the fine
    refinement from the chained estimate, where its check keeps it."""
    edges = []
    for span in tracker.config.span_edges:
        j = len(tracked) - span
        if j < 0 or j == target or tracked[j].fine is None:
            continue
        other = tracked[j]
        guess = np.linalg.inv(other.pose) @ current.pose
        transform = tracker.refine(current, other, guess, tracker.matches(current, other))
        if transform is not guess:  # refined and checked, else the chain alone says nothing new
            edges.append((len(tracked), j, transform, tracker.information(current, other, transform)))
    tracker.counts["span"] += len(edges)
    return edges


def _model(tracker: _Tracker, tracked: list[_Tracked]) -> _Tracked | None:
    """The merged clouds of the last ``model_frames`` tracked frames, in the world frame (the
    local model that each new frame's registration is refined against); None with 0."""
    n = tracker.config.model_frames
    if n < 1:
        return None
    model = tracker.o3d.geometry.PointCloud()
    for t in tracked[-n:]:
        model += tracker.o3d.geometry.PointCloud(t.cloud).transform(t.pose)  # a copy, moved to the world
    return _Tracked(-1, "model", model.voxel_down_sample(tracker.config.voxel_size))


def _release(tracked: list[_Tracked], cfg: TrackingConfig) -> None:
    """Drops the clouds of the frame that has just left the re-localisation window (and the span
    edges' reach), unless it is a keyframe (loop closures register keyframes only)."""
    i = len(tracked) - 2 - max(cfg.relocalise, cfg.model_frames)
    if i > 0 and i % cfg.keyframe_every:
        tracked[i].cloud = tracked[i].features = tracked[i].fine = None


def _close_loops(tracker: _Tracker, tracked: list[_Tracked]) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """Loop edges (source index, target index, transform, information) between keyframes of
    ``tracked`` (step 3 of the module docstring)."""
    cfg = tracker.config
    keys = list(range(0, len(tracked), cfg.keyframe_every))
    positions = np.array([tracked[i].pose[:3, 3] for i in keys])
    views = np.array([tracked[i].pose[:3, 2] for i in keys])
    cos_max = math.cos(math.radians(cfg.loop_angle_deg))
    loops = []
    for a in range(len(keys)):
        earlier = np.arange(max(0, a - cfg.loop_skip))
        if not len(earlier):
            continue
        distance = np.linalg.norm(positions[earlier] - positions[a], axis=1)
        near = earlier[(distance <= cfg.loop_radius_m) & (views[earlier] @ views[a] >= cos_max)]
        for b in near[np.argsort(distance[near])][: cfg.loops_per_keyframe]:
            source, target = tracked[keys[a]], tracked[keys[b]]
            tracker.counts["loops_tried"] += 1
            found = tracker.loop(source, target, np.linalg.inv(target.pose) @ source.pose, keys[a])
            if found is not None:
                loops.append((keys[a], keys[b], found, tracker.information(source, target, found)))
    return loops


def _optimise(tracker: _Tracker, tracked: list[_Tracked], loops, spans) -> np.ndarray:
    """Open3D's global optimisation of the pose graph: a node per tracked frame (camera-to-world),
    the pair registrations as certain edges, the loop closures and span edges as uncertain ones."""
    o3d, reg, cfg = tracker.o3d, tracker.reg, tracker.config
    graph = reg.PoseGraph()
    for t in tracked:
        graph.nodes.append(reg.PoseGraphNode(t.pose))
    for i, t in enumerate(tracked[1:], 1):
        target, transform, information = t.edge
        graph.edges.append(reg.PoseGraphEdge(i, target, transform, information, uncertain=False))
    for source, target, transform, information in [*loops, *spans]:
        graph.edges.append(reg.PoseGraphEdge(source, target, transform, information, uncertain=True))
    option = reg.GlobalOptimizationOption(max_correspondence_distance=tracker.distance,
                                          edge_prune_threshold=cfg.edge_prune_threshold,
                                          preference_loop_closure=cfg.loop_preference, reference_node=0)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(),
                                reg.GlobalOptimizationConvergenceCriteria(), option)
    return np.stack([np.asarray(node.pose) for node in graph.nodes])


def _given_anchor(frames, position: int) -> np.ndarray:
    """The given pose of the frame at ``position`` where the layout has poses, else identity."""
    records = getattr(frames, "records", None)
    if records is not None:
        pose = records[position].pose
        return np.eye(4) if pose is None else pose
    return np.eye(4)


def _where(frames) -> str:
    root = getattr(frames, "root", None)
    return f"{root}: " if root is not None else ""
