"""The tracker's settings (reconstruct.tracking_config): each is checked when the config is made."""
import pytest

from reconstruct.runtime.errors import InputError
from reconstruct.tracking_config import TrackingConfig


@pytest.mark.parametrize("fields, match", [
    ({"odometry": "sift"}, "odometry must be one of hybrid"),
    ({"icp": "plane"}, "icp must be 'colored' or 'point-to-plane'"),
    ({"min_fitness": 2.0}, r"min_fitness must lie in \[0, 1\]"),
    ({"prior_weight": -1.0}, "prior_weight must be 0 or more"),
    ({"features": -5}, "features must be 0"),
    ({"fine_voxel_size": -0.01}, "fine_voxel_size must be 0"),
    ({"span_edges": (1, 3)}, r"span_edges must be frame offsets from 2 to 9 \(max\(relocalise"),
    ({"span_edges": (6,), "model_frames": 3}, "span_edges must be frame offsets from 2 to 4"),
    ({"odometry_iterations": ()}, "odometry_iterations must be one or more counts of at least 1"),
    ({"odometry_iterations": (10, 0)}, "odometry_iterations must be one or more counts of at least 1"),
    ({"icp_iterations": 0}, "icp_iterations must be at least 1"),
    ({"feature_ransac_trials": 0}, "feature_ransac_trials must be at least 1"),
    ({"correspondence_voxels": 0.0}, "correspondence_voxels must be positive"),
    ({"keypoint_edge_depth": -0.1}, "keypoint_edge_depth must be positive"),
    ({"fine_agreement": 1.5}, r"fine_agreement must lie in \[0, 1\]"),
    ({"global_confidence": 2.0}, r"global_confidence must lie in \[0, 1\]"),
    ({"global_ransac_n": 2}, "global_ransac_n must be at least 3"),
    ({"loop_preference": -0.1}, "loop_preference must be 0 or more"),
])
def test_tracking_config_is_checked(fields, match):
    with pytest.raises(InputError, match=match):
        TrackingConfig(**fields)


def test_the_default_config_is_valid():
    TrackingConfig()
