"""Each layout's reader, on fixtures written from rendered frames and on the real data."""
import shutil

import numpy as np
import pytest

from reconstruct.readers import associate_tum, detect_format, load_frames, tum_pose
from reconstruct.readers.tum_association import read_tum_list
from reconstruct.runtime.errors import InputError
from tests.reconstruct.layouts import DEPTH_STEP, WRITERS

POSE_ATOL = 1e-6  # text round trip of poses
JPEG_COLOR_ATOL = 64  # JPEG (and ScanNet's resize) blur edges; the mean error is far lower


@pytest.fixture(scope="module")
def frames():
    from reconstruct.synthetic import RenderedSequence, demo_intrinsics, demo_poses, demo_room

    seq = RenderedSequence(demo_room(), demo_intrinsics(80, 60), demo_poses(6)[::2])
    return [seq[i] for i in range(len(seq))]


@pytest.mark.parametrize("layout", sorted(WRITERS))
def test_reader_round_trip(tmp_path, frames, layout):
    root = tmp_path / layout
    WRITERS[layout](root, frames)
    assert detect_format(root) == layout
    seq = load_frames(root, workers=0)
    assert len(seq) == len(frames)
    assert seq.format == layout
    for got, want in zip(seq, frames):
        np.testing.assert_allclose(got.pose, want.pose, atol=POSE_ATOL)
        np.testing.assert_allclose(got.depth, want.depth, atol=DEPTH_STEP[layout] / 2 + 1e-6)
        assert got.color.shape == want.color.shape
        error = np.abs(got.color.astype(int) - want.color.astype(int))
        assert error.max() <= JPEG_COLOR_ATOL and error.mean() < 6
        np.testing.assert_allclose(got.intrinsics.matrix, want.intrinsics.matrix, atol=1e-6)


def test_stride_max_frames_and_depth_options(tmp_path, frames):
    WRITERS["dvmvs"](tmp_path / "s", frames)
    seq = load_frames(tmp_path / "s", stride=2, max_frames=1, max_depth=1.0, workers=0)
    assert len(seq) == 1
    np.testing.assert_allclose(seq.poses[0], frames[0].pose, atol=POSE_ATOL)
    assert seq[0].depth.max() <= 1.0


def test_batched_iteration_matches_direct_access(tmp_path, frames, monkeypatch):
    from reconstruct.readers import decoding

    monkeypatch.setattr(decoding, "FRAMES_PER_WORKER", 1)  # batches of 2: several batches, one short
    WRITERS["7scenes"](tmp_path / "p", frames)
    seq = load_frames(tmp_path / "p", workers=2)
    assert len(seq) > 2 and len(seq) % 2 == 1
    decoded = list(seq)
    assert len(decoded) == len(seq)
    for i, frame in enumerate(decoded):
        np.testing.assert_array_equal(frame.depth, seq[i].depth)
        np.testing.assert_array_equal(frame.color, seq[i].color)
    survey = list(seq.depth_frames([2, 0]))
    np.testing.assert_array_equal(survey[0].depth, seq[2].depth)
    np.testing.assert_array_equal(survey[1].depth, seq[0].depth)


def test_7scenes_65535_is_invalid_depth(tmp_path, frames):
    from PIL import Image

    WRITERS["7scenes"](tmp_path / "i", frames)
    path = tmp_path / "i" / "frame-000000.depth.png"
    raw = np.asarray(Image.open(path)).copy()
    raw[:5] = 65535
    Image.fromarray(raw).save(path)
    assert np.all(load_frames(tmp_path / "i", workers=0)[0].depth[:5] == 0)


def test_real_dvmvs_hololens(hololens_dir):
    seq = load_frames(hololens_dir, workers=0)
    assert seq.format == "dvmvs" and len(seq) == 187
    k = seq.intrinsics
    assert (k.width, k.height) == (540, 360)
    assert k.fx == pytest.approx(495.56, abs=0.01) and k.cy == pytest.approx(169.19, abs=0.01)
    first = np.loadtxt(hololens_dir / "poses.txt", max_rows=1).reshape(4, 4)
    frame = seq[0]
    np.testing.assert_allclose(frame.pose, first)
    valid = frame.depth[frame.depth > 0]
    assert 0.3 < np.median(valid) < 6.5  # metres, from millimetres
    assert frame.color.shape == (360, 540, 3)


def test_real_tum_index_association(tum_pairs_dir):
    rgb = read_tum_list(tum_pairs_dir / "rgb.txt")
    depth = read_tum_list(tum_pairs_dir / "depth.txt")
    gt = read_tum_list(tum_pairs_dir / "groundtruth.txt")
    assert len(rgb) == len(depth) == 798
    matched = associate_tum(rgb, depth, gt)
    # fr1/xyz: nearly every depth frame has an RGB frame within 20 ms and mocap around it.
    assert 780 <= len(matched) <= 798
    t, rgb_file, depth_file, pose = matched[0]
    assert rgb_file.startswith("rgb/") and depth_file.startswith("depth/")
    assert abs(float(rgb_file[4:-4]) - t) <= 0.02
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6)


def test_real_tum_frames(tmp_path, tum_pairs_dir):
    """The real fr1/xyz pairs, laid out as a TUM sequence."""
    root = tmp_path / "fr1_xyz"
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb, depth, gt = [], [], []
    for i, (case, which) in enumerate([("case_1", "prev"), ("case_1", "curr"), ("case_2", "prev")]):
        t = 100.0 + i
        shutil.copy(tum_pairs_dir / case / f"img_{which}.png", root / "rgb" / f"{t:.6f}.png")
        shutil.copy(tum_pairs_dir / case / f"dep_{which}.png", root / "depth" / f"{t:.6f}.png")
        rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
        depth.append(f"{t:.6f} depth/{t:.6f}.png")
        gt.append(f"{t:.4f} " + (tum_pairs_dir / case / f"pose_{which}.txt").read_text().strip())
    for name, lines in (("rgb.txt", rgb), ("depth.txt", depth), ("groundtruth.txt", gt)):
        (root / name).write_text("\n".join(lines) + "\n")
    shutil.copy(tum_pairs_dir / "kinect_params.txt", root / "kinect_params.txt")
    seq = load_frames(root, workers=0)
    assert len(seq) == 3 and seq.intrinsics.fx == 525
    frame = seq[0]
    values = (tum_pairs_dir / "case_1" / "pose_prev.txt").read_text().split()
    np.testing.assert_allclose(frame.pose, tum_pose([float(v) for v in values]))
    valid = frame.depth[frame.depth > 0]
    assert 0.4 < np.median(valid) < 4.0  # a desk seen from about a metre


# -- bad input ---------------------------------------------------------------------------------

def test_missing_folder(tmp_path):
    with pytest.raises(InputError, match="no such folder"):
        load_frames(tmp_path / "nope")


def test_unknown_layout_lists_what_was_looked_for(tmp_path):
    with pytest.raises(InputError) as err:
        load_frames(tmp_path)
    for name in WRITERS:
        assert name in str(err.value)


def test_corrupt_image_names_the_file(tmp_path, frames):
    WRITERS["dvmvs"](tmp_path / "c", frames)
    bad = tmp_path / "c" / "images" / "00001.png"
    bad.write_bytes(bad.read_bytes()[:200])
    seq = load_frames(tmp_path / "c", workers=0)
    with pytest.raises(InputError, match="00001.png: cannot decode image"):
        list(seq)
    with pytest.raises(InputError, match="00001.png: cannot decode image"):
        list(load_frames(tmp_path / "c", workers=1))


def test_depth_color_size_mismatch(tmp_path, frames):
    from PIL import Image

    WRITERS["7scenes"](tmp_path / "m", frames)
    path = tmp_path / "m" / "frame-000002.color.png"
    Image.open(path).resize((40, 30)).save(path)
    with pytest.raises(InputError, match="frame-000002.color.png: color is 40x30 but its depth"):
        list(load_frames(tmp_path / "m", workers=0))


def test_pose_count_mismatch(tmp_path, frames):
    WRITERS["dvmvs"](tmp_path / "n", frames)
    lines = (tmp_path / "n" / "poses.txt").read_text().splitlines()
    (tmp_path / "n" / "poses.txt").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(InputError, match="has 2 poses but there are 3 frames"):
        load_frames(tmp_path / "n")


def test_non_finite_pose(tmp_path, frames):
    WRITERS["7scenes"](tmp_path / "f", frames)
    (tmp_path / "f" / "frame-000001.pose.txt").write_text("-inf -inf -inf -inf\n" * 4)
    with pytest.raises(InputError, match="frame-000001.pose.txt: pose has non-finite"):
        load_frames(tmp_path / "f")


def test_missing_pose(tmp_path, frames):
    WRITERS["scannet"](tmp_path / "p", frames)
    (tmp_path / "p" / "pose" / "1.txt").unlink()
    with pytest.raises(InputError, match="1.txt: pose file is missing"):
        load_frames(tmp_path / "p")


def test_intrinsics_of_the_wrong_shape(tmp_path, frames):
    WRITERS["dvmvs"](tmp_path / "k", frames)
    np.savetxt(tmp_path / "k" / "K.txt", np.eye(2))
    with pytest.raises(InputError, match="K.txt: expected a 3x3"):
        load_frames(tmp_path / "k")
