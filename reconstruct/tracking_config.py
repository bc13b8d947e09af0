"""How :func:`reconstruct.tracking.estimate_trajectory` tracks a sequence: :class:`TrackingConfig`.

Besides the choices that shape the tracker (its losses, voxel sizes, and the thresholds that
accept, reject or drop a registration), every internal of a registration (iteration counts,
neighbourhoods, RANSAC's budget, the pose graph's weights) is a field, beside the step it tunes.
Distances are in metres, angles in degrees. A field is checked when the config is made
(:class:`~reconstruct.runtime.errors.InputError`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.runtime.errors import InputError

#: Dense odometry's losses (``TrackingConfig.odometry``) and Open3D's names for them.
ODOMETRY_METHODS = {"hybrid": "Hybrid", "point-to-plane": "PointToPlane", "intensity": "Intensity"}


@dataclass(frozen=True)
class TrackingConfig:
    """How :func:`~reconstruct.tracking.estimate_trajectory` tracks a sequence (distances in metres,
    angles in degrees)."""

    odometry: str = "hybrid"
    """Loss of Open3D's dense RGB-D odometry: 'hybrid' (depth and intensity), 'point-to-plane' or
    'intensity'."""
    odometry_iterations: tuple[int, ...] = (10, 5, 3)
    """Dense odometry's iterations at each level of its image pyramid, coarse to fine (Open3D's
    defaults); as many levels as numbers."""
    icp: str = "colored"
    """The ICP that refines every registration: 'colored' (Park et al. 2017: geometry and colour, so
    that a floor or a wall, along which geometry alone slides, is held by its texture) or
    'point-to-plane'."""
    icp_iterations: int = 30
    """Iterations of each ICP at most (frame-to-model, loop closures)."""
    voxel_size: float = 0.05
    """Each frame's point cloud is downsampled to this for ICP and global registration."""
    correspondence_voxels: float = 1.5
    """ICP, fitness, information matrices and the pose graph pair a point with the other cloud's
    within this many voxels (of ``voxel_size``; of ``fine_voxel_size`` in the fine refinement)."""
    normal_radius_voxels: float = 2.0
    """Each cloud's normals are fitted to its points within this many voxels ..."""
    normal_neighbours: int = 30
    """... and to this many of them at most."""
    fine_voxel_size: float = 0.02
    """The registration kept for a pair is refined by coloured ICP between the two frames' clouds
    downsampled to this (every pixel, not ``pixel_stride``); 0: not refined."""
    fine_iterations: int = 30
    """Iterations of the fine refinement at most."""
    fine_agreement: float = 0.8
    """The fine refinement is kept only where it keeps this share of the keypoints' agreement with
    the registration it refines."""
    pixel_stride: int = 0
    """Every this-many-th pixel of the depth image makes the point cloud; 0: about ``cloud_width``
    pixels across the image."""
    cloud_width: int = 320
    """With ``pixel_stride`` 0, the stride that samples about this many pixels across the image
    (at least 1); the keypoints are detected in the image binned by the same stride."""
    max_depth: float = 4.0
    """Depth beyond this is not used for tracking (the fusion's ``max_depth`` in a pipeline)."""
    min_fitness: float = 0.3
    """A pair counts as registered when at least this share of the frame's points lies within
    ``correspondence_voxels`` of the other frame's surface after ICP."""
    accept_fitness: float = 0.6
    """Dense odometry with at least this fitness is accepted as it is; below it, the pair is also
    registered globally and the better of the two kept."""
    prior_weight: float = 1.0
    """When candidates are compared, each metre that a candidate's step departs from the
    prediction (constant velocity, or the last pose when re-localising) costs this much fitness:
    in a room a wrong registration can overlap the merged model as well as the right one."""
    max_step_m: float = 0.5
    """Between consecutive frames, a camera that moves farther than this has jumped: the pair is
    registered again globally, and dropped if it still jumps."""
    max_step_deg: float = 45.0
    """The same for the camera's rotation."""
    fpfh_radius_voxels: float = 5.0
    """Global registration's FPFH features describe each point's neighbours within this many voxels ..."""
    fpfh_neighbours: int = 100
    """... and this many of them at most."""
    global_mutual_filter: bool = True
    """Global registration pairs FPFH features only where each is the other's nearest."""
    global_ransac_n: int = 3
    """Correspondences that each of global registration's RANSAC trials fits a transform to."""
    global_edge_length: float = 0.9
    """A RANSAC trial is rejected unless its edges' lengths in the two clouds agree within this
    ratio (Open3D's ``CorrespondenceCheckerBasedOnEdgeLength``)."""
    global_iterations: int = 100000
    """RANSAC trials of global registration at most ..."""
    global_confidence: float = 0.999
    """... fewer once a transform is found with this confidence."""
    model_frames: int = 8
    """Each registered frame is refined by ICP against the merged clouds of this many tracked
    frames before it, in the world frame (frame-to-model, which drifts less than frame-to-frame;
    0: frame-to-frame only)."""
    relocalise: int = 3
    """Tracked frames before the last one that a lost frame is registered to, globally."""
    max_lost_share: float = 0.5
    """Tracking has failed when more than this share of the frames with depth is lost."""
    min_points: int = 100
    """A frame with fewer points than this after downsampling is not tracked (dropped)."""
    keyframe_every: int = 5
    """Every this-many-th tracked frame is a keyframe, tried for loop closures."""
    loop_radius_m: float = 1.5
    """Keyframes whose cameras stand within this of each other (in the current estimate) are tried."""
    loop_angle_deg: float = 60.0
    """... and whose viewing directions differ by at most this."""
    loop_skip: int = 2
    """The keyframes just before a keyframe are not tried (their frames are chained already)."""
    loops_per_keyframe: int = 3
    """Loop closures tried per keyframe at most (the nearest cameras first)."""
    loop_coarse_reach: float = 2.0
    """A loop closure's ICP runs first with this many times the correspondence distance, then with
    it: two keyframes start farther from their fit than consecutive frames."""
    min_loop_fitness: float = 0.4
    """A loop registration joins the pose graph with at least this fitness."""
    min_loop_agreement: float = 0.3
    """... and, where the two keyframes' keypoints match, with at least this share of them agreeing."""
    optimise: bool = True
    """Optimise the pose graph (False: the chained pair registrations alone)."""
    edge_prune_threshold: float = 0.25
    """The pose graph prunes an uncertain edge whose line-process weight ends below this (Open3D's
    ``edge_prune_threshold``)."""
    loop_preference: float = 0.1
    """Weight of the uncertain edges (loop closures, span edges) against the certain ones in the
    pose graph (Open3D's ``preference_loop_closure``)."""
    features: int = 600
    """ORB keypoints detected per frame (scikit-image), each with its depth: matched between frames and
    fitted by RANSAC, they give a candidate that holds across fast turns, where dense odometry has
    left its basin, and a texture check that a floor or a wall cannot slide along; 0: none."""
    orb_fast_threshold: float = 0.05
    """ORB's FAST corner threshold (scikit-image's ``fast_threshold``, on intensities in [0, 1])."""
    orb_scales: int = 5
    """Scales of ORB's image pyramid."""
    keypoint_edge_depth: float = 0.05
    """A keypoint whose 3x3 pixels' depths spread more than this share of its depth sits on a depth
    edge (its depth is the one side's or a flying pixel's) and is not used."""
    match_ratio: float = 0.8
    """Two keypoints match when they are each other's nearest descriptors and the nearest is
    closer than this share of the distance to the second nearest (the ratio test)."""
    feature_ransac_trials: int = 200
    """Triples of matched keypoints that the feature RANSAC tries per pair."""
    feature_weight: float = 1.0
    """When candidates are compared, the share of the matched keypoints that a candidate brings
    within ``feature_distance`` of their counterparts adds this much (times the share) to its fitness."""
    feature_distance: float = 0.05
    """A matched keypoint pair agrees with a transform when it brings them within this."""
    min_matches: int = 12
    """Keypoint matches a pair needs for its feature candidate and check."""
    slide_agreement: float = 0.5
    """A feature candidate whose ICP refinement keeps less than this share of its keypoints'
    agreement has slid (along a floor or a wall): its unrefined fit is a candidate too."""
    span_edges: tuple[int, ...] = (3, 6)
    """Each frame is also registered to the tracked frames this many before it: the fine
    refinement from the chained estimate, kept where its check keeps it. Those registrations join
    the pose graph as uncertain edges, so that the pairs' errors average out over a few frames
    instead of adding up along the chain; (): none. Each at least 2 and at most
    ``max(relocalise, model_frames) + 1`` (the frames whose fine clouds are still kept); none
    without ``fine_voxel_size`` or ``optimise``."""

    def __post_init__(self):
        if self.odometry not in ODOMETRY_METHODS:
            raise InputError(f"tracking odometry must be one of {', '.join(ODOMETRY_METHODS)}, got {self.odometry!r}")
        if self.icp not in ("colored", "point-to-plane"):
            raise InputError(f"tracking icp must be 'colored' or 'point-to-plane', got {self.icp!r}")
        if not self.fine_voxel_size >= 0:
            raise InputError(f"tracking fine_voxel_size must be 0 (none) or positive, got {self.fine_voxel_size}")
        for name in ("voxel_size", "max_depth", "max_step_m", "max_step_deg", "loop_radius_m", "loop_angle_deg",
                     "correspondence_voxels", "normal_radius_voxels", "fpfh_radius_voxels", "loop_coarse_reach",
                     "orb_fast_threshold", "keypoint_edge_depth"):
            if not getattr(self, name) > 0:
                raise InputError(f"tracking {name} must be positive, got {getattr(self, name)}")
        for name in ("min_fitness", "accept_fitness", "min_loop_fitness", "max_lost_share", "fine_agreement",
                     "slide_agreement", "match_ratio", "global_edge_length", "global_confidence",
                     "edge_prune_threshold"):
            if not 0 <= getattr(self, name) <= 1:
                raise InputError(f"tracking {name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("prior_weight", "loop_preference"):
            if not getattr(self, name) >= 0:
                raise InputError(f"tracking {name} must be 0 or more, got {getattr(self, name)}")
        if int(self.pixel_stride) < 0:
            raise InputError(f"tracking pixel_stride must be 0 (automatic) or more, got {self.pixel_stride}")
        if not self.feature_weight >= 0 or not self.feature_distance > 0:
            raise InputError(f"tracking feature_weight must be 0 or more and feature_distance positive, got "
                             f"{self.feature_weight} and {self.feature_distance}")
        if int(self.features) < 0:
            raise InputError(f"tracking features must be 0 (none) or more, got {self.features}")
        reach = max(int(self.relocalise), int(self.model_frames)) + 1
        if not all(isinstance(k, (int, np.integer)) and 2 <= k <= reach for k in self.span_edges):
            raise InputError(f"tracking span_edges must be frame offsets from 2 to {reach} "
                             f"(max(relocalise, model_frames) + 1), got {self.span_edges!r}")
        if not self.odometry_iterations or not all(int(n) >= 1 for n in self.odometry_iterations):
            raise InputError(f"tracking odometry_iterations must be one or more counts of at least 1, "
                             f"got {self.odometry_iterations!r}")
        if int(self.global_ransac_n) < 3:
            raise InputError(f"tracking global_ransac_n must be at least 3, got {self.global_ransac_n}")
        for name in ("keyframe_every", "min_points", "min_matches", "icp_iterations", "fine_iterations",
                     "cloud_width", "normal_neighbours", "fpfh_neighbours", "global_iterations", "orb_scales",
                     "feature_ransac_trials"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"tracking {name} must be at least 1, got {getattr(self, name)}")

