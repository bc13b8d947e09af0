"""One test per row of the "Bad inputs" table in docs/bad-inputs.md: what sc-reconstruct says
(one line) and its exit code, and that a failed run writes nothing.

Each test is registered with its row (:func:`row`); :func:`test_the_readme_table_and_the_tests_agree`
checks that every row of the table has its test and every test its row.
"""
import json
import logging
import os
import re
import struct
import zlib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from complete.cli.reconstruct import main
from tests.conftest import REPO
from tests.reconstruct.layouts import write_scan

#: Table row (docs/bad-inputs.md) -> the test that covers it.
ROWS: dict[str, str] = {}
#: Rows whose tests live in other modules.
ROWS_TESTED_ELSEWHERE = {
    "Ctrl-C (SIGINT), at any stage": "test_signals.py::test_a_signal_leaves_nothing_behind",
    "SIGTERM, at any stage": "test_signals.py::test_a_signal_leaves_nothing_behind",
    "Weights that are missing (`--weights DIR`)": "tests/complete/test_cli.py::test_bad_weights_exit_2_before_fusion",
    "Weights that are truncated or corrupt": "tests/complete/test_cli.py::test_bad_weights_exit_2_before_fusion",
    "Weights of another architecture": "tests/complete/test_cli.py::test_bad_weights_exit_2_before_fusion",
    "Weights of another format or architecture version":
        "tests/complete/test_cli.py::test_bad_weights_exit_2_before_fusion",
    "Weights without the finest level": "tests/complete/test_cli.py::test_bad_weights_exit_2_before_fusion",
    "Damaged shipped weights (no `--weights`)":
        "tests/complete/test_cli.py::test_damaged_shipped_weights_exit_2_before_fusion",
    "`--color semantic` on a run that does not complete":
        "tests/complete/test_cli.py::test_semantic_colour_without_a_completion_exits_2_before_fusion",
    "An output that is a folder (`--out`, `--snapshot`), `--force` or not":
        "tests/complete/test_output_paths.py::test_a_bad_output_path_exits_2_and_leaves_everything_as_it_was",
    "`--save-grids` naming a file, or an output inside a file":
        "tests/complete/test_output_paths.py::test_a_bad_output_path_exits_2_and_leaves_everything_as_it_was",
    "Two outputs that are one file (a link)":
        "tests/complete/test_output_paths.py::test_a_bad_output_path_exits_2_and_leaves_everything_as_it_was",
    "A write or rename that fails while the outputs are published":
        "tests/reconstruct/test_publish.py::test_a_failure_at_any_write_or_rename_leaves_the_folder_as_it_was",
    "Another run writes the same outputs meanwhile":
        "tests/reconstruct/test_publish.py::test_two_runs_on_the_same_outputs_leave_one_runs_set",
    "Poses that put the frames kilometres apart (a pose in millimetres, a lost track)":
        "tests/reconstruct/test_fusion.py::test_frames_kilometres_apart_fail_the_survey_in_one_line",
    "`--rgbd-list`: a list that cannot be read or names no scan":
        "tests/complete/test_batch.py::test_a_list_that_names_no_scan_is_refused",
    "`--rgbd-list`: two scans of one folder name": "tests/complete/test_batch.py::test_a_batch_refuses_two_scans_of_one_name",
    "`--rgbd-list` with an option that names one scan's output (`--out`, `--snapshot`, `--save-poses`, `--save-grids`)":
        "tests/complete/test_batch.py::test_a_batch_refuses_single_scan_outputs",
    "`--workers`, `--engine` or `--snapshots` without `--rgbd-list`":
        "tests/complete/test_batch.py::test_batch_options_without_a_list_are_refused",
    "`--rgbd-list`: a scan that fails": "tests/complete/test_cluster.py::test_a_batch_goes_past_a_broken_scan_and_says_why",
    "`--engine` without the cluster extra": "tests/complete/test_batch.py::test_the_engine_without_the_extra_exits_3",
    "`--engine tcp://HOST:PORT` where no scheduler answers":
        "tests/reconstruct/test_engine.py::test_a_scheduler_that_does_not_answer_is_named",
    "`--poses estimate`: more than half of the frames cannot be tracked":
        "tests/reconstruct/test_tracking.py::test_frames_that_cannot_be_tracked_fail_in_one_line",
    "`--poses estimate`: a frame cannot be tracked":
        "tests/reconstruct/test_tracking.py::test_a_frame_from_elsewhere_is_dropped_and_reported",
}


def row(name: str):
    """Registers the decorated test as the one of table row ``name``."""
    def register(test):
        ROWS[name] = test.__name__
        return test
    return register


def readme_rows() -> list[str]:
    """The first column of the "Bad inputs" table in docs/bad-inputs.md (the table whose header
    starts with "Case")."""
    lines = (REPO / "docs" / "bad-inputs.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| Case |"))
    table = []
    for line in lines[start + 2:]:  # after the header and its |---| line
        if not line.startswith("| "):
            break
        table.append(line)
    return [line.split("|")[1].strip() for line in table]


def test_the_readme_table_and_the_tests_agree():
    assert sorted(readme_rows()) == sorted({**ROWS, **ROWS_TESTED_ELSEWHERE})


def fails_cleanly(capsys, args, out_dir, match, code=2):
    """Run sc-reconstruct: exit ``code``, one line on stderr that holds ``match``, no file written."""
    assert main(args) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sc-reconstruct: error:"), err
    assert match in err[0], err[0]
    assert list(out_dir.iterdir()) == []  # no mesh, no partial file
    return err[0]


def cli(root, out_dir, *more):
    return ["--rgbd", str(root), "--out", str(out_dir / "m.ply"), "--no-complete", *more]


def _write_png16(path, rgb: np.ndarray):
    """(H, W, 3) uint8 colour as a 16-bit RGB PNG (Pillow writes 16 bits for grey only)."""
    rows = (rgb.astype(np.uint16) * 257).astype(">u2")
    raw = b"".join(b"\x00" + rows[r].tobytes() for r in range(rgb.shape[0]))
    ihdr = struct.pack(">IIBBBBB", rgb.shape[1], rgb.shape[0], 16, 2, 0, 0, 0)

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw))
                     + chunk(b"IEND", b""))


# -- the sequence folder ----------------------------------------------------------------------

@row("The sequence folder does not exist")
def test_missing_folder(tmp_path, out_dir, capsys):
    fails_cleanly(capsys, cli(tmp_path / "nope", out_dir), out_dir, "no such folder")


@row("No known layout in the folder")
def test_unknown_layout(tmp_path, out_dir, capsys):
    (tmp_path / "scan").mkdir()
    fails_cleanly(capsys, cli(tmp_path / "scan", out_dir), out_dir, "unknown RGB-D layout")


# -- intrinsics and poses ---------------------------------------------------------------------

@row("A text file that is not numbers (intrinsics, poses)")
def test_text_that_is_not_numbers(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    (root / "K.txt").write_text("fx = 525\nfy = 525\n")
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "K.txt: intrinsics must be whitespace-separated numbers")


@row("Intrinsics of the wrong shape")
def test_intrinsics_of_the_wrong_shape(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    np.savetxt(root / "K.txt", np.ones((2, 3)))
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "K.txt: expected a 3x3")


@row("Principal point outside the image")
def test_principal_point_outside_the_image(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    np.savetxt(root / "K.txt", [[1000, 0, 960], [0, 1000, 540], [0, 0, 1]])  # a 1920x1080 colour camera's
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "K.txt: principal point (960, 540) lies outside the 80x60")


@row("Intrinsics for another image size than the depth")
def test_intrinsics_for_another_size(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames, "redwood")
    pinhole = json.loads((root / "intrinsic.json").read_text())
    (root / "intrinsic.json").write_text(json.dumps({**pinhole, "width": 640, "height": 480}))
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "depth is 80x60 but the sequence's intrinsics are for 640x480")


@row("A pose file is missing")
def test_missing_pose_file(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames, "7scenes")
    (root / "frame-000003.pose.txt").unlink()
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "frame-000003.pose.txt: pose file is missing")


@row("Fewer or more poses than frames")
def test_pose_count_mismatch(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    np.savetxt(root / "poses.txt", np.loadtxt(root / "poses.txt")[:-2])
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "has 46 poses but there are 48 frames")


@row("A pose with NaN or Inf")
def test_non_finite_pose(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    poses = np.loadtxt(root / "poses.txt")
    poses[4, 3] = np.inf
    np.savetxt(root / "poses.txt", poses)
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "poses.txt line 5: pose has non-finite")


def _bend_pose(root, rotation_factor: np.ndarray):
    """Line 3 of poses.txt with its rotation part multiplied by ``rotation_factor`` (3, 3)."""
    poses = np.loadtxt(root / "poses.txt")
    pose = poses[2].reshape(4, 4)
    pose[:3, :3] = pose[:3, :3] @ rotation_factor
    poses[2] = pose.reshape(-1)
    np.savetxt(root / "poses.txt", poses)


@row("A pose that scales (not rigid)")
def test_pose_that_scales(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    _bend_pose(root, 1.25 * np.eye(3))
    fails_cleanly(capsys, cli(root, out_dir), out_dir,
                  "poses.txt line 3: pose is not a rigid transform: its rotation part scales by 1.25 (a similarity")


@row("A pose that shears (not rigid)")
def test_pose_that_shears(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    _bend_pose(root, np.array([[1, 0.2, 0], [0, 1, 0], [0, 0, 1]]))
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "its rotation part scales and shears (singular values")


# -- TUM lists --------------------------------------------------------------------------------

def _shift_times(path, seconds: float):
    lines = [line.split(" ", 1) for line in path.read_text().splitlines() if not line.startswith("#")]
    path.write_text("".join(f"{float(t) + seconds:.6f} {rest}\n" for t, rest in lines))


@row("TUM: no colour image within 20 ms of any depth image")
def test_tum_no_colour_within_the_tolerance(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames[:6], "tum")
    _shift_times(root / "rgb.txt", 1000.0)  # another recording's clock
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "no depth image has a colour image within 0.02 s (the closest "
                                                       "pair is 1e+03 s apart")


@row("TUM: no groundtruth pose around the frames")
def test_tum_no_pose_around_the_frames(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames[:6], "tum")
    _shift_times(root / "groundtruth.txt", 100.0)
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "has a groundtruth pose within 0.02 s (depth.txt spans")


@row("A TUM list with a bad line or a NaN timestamp")
def test_tum_nan_timestamp(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames[:6], "tum")
    with open(root / "rgb.txt", "a") as f:
        f.write("nan rgb/late.png\n")
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "rgb.txt:10: timestamp must be a finite number of seconds")


# -- images -----------------------------------------------------------------------------------

@row("A corrupt or truncated image")
def test_corrupt_image(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    bad = root / "depth" / "00007.png"
    bad.write_bytes(bad.read_bytes()[:100])
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "00007.png: cannot decode image, the file is corrupt")


@row("An image header with huge dimensions")
def test_huge_image_header(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    path = root / "depth" / "00000.png"
    data = bytearray(path.read_bytes())
    data[16:24] = struct.pack(">II", 60000, 60000)  # IHDR's width and height
    path.write_bytes(bytes(data))
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "00000.png: the image header says 60000x60000 pixels")


@row("Depth and colour of different sizes")
def test_depth_color_size_mismatch(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    path = root / "images" / "00003.png"
    Image.open(path).resize((40, 30)).save(path)
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "color is 40x30 but its depth")


@row("8-bit depth images")
def test_8_bit_depth(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    for path in (root / "depth").glob("*.png"):
        Image.fromarray((np.asarray(Image.open(path)) // 32).astype(np.uint8)).save(path)  # a depth "preview"
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "00000.png: depth is an 8-bit image")


def _rescale_depth(root, factor: float):
    for path in (root / "depth").glob("*.png"):
        raw = np.asarray(Image.open(path)).astype(np.float64) * factor
        Image.fromarray(np.rint(np.minimum(raw, 65535)).astype(np.uint16)).save(path)


@row("Depth in 0.1 mm read as millimetres")
def test_depth_in_tenths_of_millimetres(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    _rescale_depth(root, 10.0)
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "the depth looks like 0.1 mm; pass --depth-scale 10000")
    assert main(cli(root, out_dir, "--depth-scale", "10000")) == 0  # the way out works


@row("Depth in whole metres in a 16-bit PNG")
def test_depth_in_whole_metres(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    _rescale_depth(root, 1e-3)
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "the depth looks like whole metres stored as 16-bit integers")


def _blank_depth(root, every: int):
    for path in sorted((root / "depth").glob("*.png"))[::every]:
        Image.fromarray(np.zeros((60, 80), np.uint16)).save(path)


@row("Depth invalid in every frame")
def test_depth_invalid_everywhere(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames)
    _blank_depth(root, 1)
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "depth is invalid everywhere in all 24 surveyed frames")


def _folded_warnings(caplog, kind: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING and kind in r.getMessage()]


def runs_with_one_warning(caplog, capsys, args, kind: str, fused: int = 48) -> str:
    """Run sc-reconstruct: it fuses ``fused`` frames and logs ``kind`` in one warning."""
    assert main(args) == 0
    warnings = _folded_warnings(caplog, kind)
    assert len(warnings) == 1, warnings
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith(f"sc-reconstruct: {fused} frames")
    return warnings[0]


@row("Depth invalid in some frames")
def test_depth_invalid_in_some_frames(tmp_path, scan_frames, out_dir, capsys, caplog):
    root = write_scan(tmp_path, scan_frames)
    _blank_depth(root, 2)
    warning = runs_with_one_warning(caplog, capsys, cli(root, out_dir), "depth is 0 (invalid) everywhere", fused=24)
    assert warning.startswith("24 of 48 frames: depth is 0 (invalid) everywhere; frame skipped (first: ")
    assert warning.endswith("00000.png; -v lists them all)")
    # -v lists every frame as well (the CLI's -v sets the level to INFO; pytest's handler owns the root)
    caplog.clear()
    caplog.set_level(logging.INFO, logger="reconstruct")
    assert main(cli(root, out_dir, "--force", "-v")) == 0
    assert len(_folded_warnings(caplog, "depth is 0 (invalid) everywhere")) == 24 + 1


@row("RGBA colour images")
def test_rgba_colour(tmp_path, scan_frames, out_dir, capsys, caplog):
    root = write_scan(tmp_path, scan_frames)
    for path in (root / "images").glob("*.png"):
        Image.open(path).convert("RGBA").save(path)
    warning = runs_with_one_warning(caplog, capsys, cli(root, out_dir), "alpha channel")
    assert warning.startswith("48 of 48 frames: colour has an alpha channel; dropped")


@row("16-bit colour images")
def test_16_bit_colour(tmp_path, scan_frames, out_dir, capsys, caplog):
    root = write_scan(tmp_path, scan_frames)
    for path, frame in zip(sorted((root / "images").glob("*.png")), scan_frames):
        _write_png16(path, frame.color)
    warning = runs_with_one_warning(caplog, capsys, cli(root, out_dir), "16-bit")
    assert warning.startswith("48 of 48 frames: colour is 16-bit; converted to 8 bits")
    import trimesh

    assert trimesh.load(out_dir / "m.ply", process=False).visual.vertex_colors[:, :3].std() > 10  # real colour


@row("Too little seen to make a mesh")
def test_too_little_seen(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames[:2])
    fails_cleanly(capsys, cli(root, out_dir), out_dir, "so the mesh is empty")


# -- resources and outputs --------------------------------------------------------------------

@row("A run that needs more memory than is available")
def test_more_memory_than_available(tmp_path, scan_frames, out_dir, capsys, monkeypatch):
    from complete.pipeline import Pipeline
    from reconstruct import resources

    monkeypatch.setattr(resources, "available_memory", lambda: (2 ** 30, "a 1 GB test limit"))
    monkeypatch.setattr(Pipeline, "fuse", lambda *a: pytest.fail("fusion started"))
    root = write_scan(tmp_path, scan_frames)
    line = fails_cleanly(capsys, cli(root, out_dir, "--voxel-size", "0.005", "--save-grids", str(out_dir / "g")),
                         out_dir, "of memory")
    assert re.search(r"more than the 819\.\d MB it may use \(80% of 1\.0 GB available: a 1 GB test limit\); "
                     r"use a larger --voxel-size \(0\.0\d+ m fits\)", line), line


@row("An option out of range (`--stride 0`, `--depth-scale 0`, `--voxel-size 0.0001`, `--max-depth -1`, "
     "`--min-confidence 1.5`, `--adapt -1`)")
@pytest.mark.parametrize("option, value, match", [("--stride", "0", "--stride must be >= 1"),
                                                  ("--depth-scale", "0", "--depth-scale must be a positive"),
                                                  ("--voxel-size", "0.0001", "--voxel-size must be between"),
                                                  ("--max-depth", "-1", "--max-depth must be a positive"),
                                                  ("--min-confidence", "1.5", "--min-confidence must be in"),
                                                  ("--adapt", "-1", "--adapt must be a number of seconds")])
def test_option_out_of_range(tmp_path, scan_frames, out_dir, capsys, option, value, match):
    root = write_scan(tmp_path, scan_frames[:2])
    fails_cleanly(capsys, cli(root, out_dir, option, value), out_dir, match)


@row("The output folder does not exist")
def test_out_in_a_missing_folder(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames[:2])
    fails_cleanly(capsys, ["--rgbd", str(root), "--out", str(out_dir / "no" / "m.ply")], out_dir, "does not exist")


@row("The output exists")
def test_existing_output(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames[:2])
    (tmp_path / "m.ply").write_text("keep me")
    assert main(["--rgbd", str(root), "--out", str(tmp_path / "m.ply")]) == 2
    assert "already exists; pass --force" in capsys.readouterr().err
    assert (tmp_path / "m.ply").read_text() == "keep me"


@row("An unsupported output extension")
def test_unsupported_extension(tmp_path, scan_frames, out_dir, capsys):
    root = write_scan(tmp_path, scan_frames[:2])
    fails_cleanly(capsys, ["--rgbd", str(root), "--out", str(out_dir / "m.stl")], out_dir, "unsupported mesh extension")


@row("The output folder is not writable")
def test_unwritable_output_folder(tmp_path, scan_frames, out_dir, capsys, monkeypatch):
    from reconstruct.readers import FrameSequence

    monkeypatch.setattr(FrameSequence, "__iter__", lambda self: pytest.fail("a frame was read"))
    root = write_scan(tmp_path, scan_frames[:2])
    if os.geteuid() == 0:  # root writes in any folder; nobody creates files in /proc
        if not Path("/proc/self").is_dir():
            pytest.skip("running as root, and there is no /proc to write in")
        out = Path("/proc/m.ply")
    else:
        out = out_dir / "m.ply"
        out_dir.chmod(0o500)
    try:
        assert main(["--rgbd", str(root), "--out", str(out)]) == 2
    finally:
        out_dir.chmod(0o700)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{out.parent}: cannot write the outputs here" in err[0], err


@row("The output disk is full")
def test_full_output_disk(tmp_path, scan_frames, out_dir, capsys, monkeypatch):
    from reconstruct import resources
    from reconstruct.readers import FrameSequence

    monkeypatch.setattr(resources.shutil, "disk_usage", lambda folder: SimpleNamespace(free=3 << 20))
    monkeypatch.setattr(FrameSequence, "__iter__", lambda self: pytest.fail("a frame was read"))
    root = write_scan(tmp_path, scan_frames[:2])
    fails_cleanly(capsys, cli(root, out_dir), out_dir, f"{out_dir}: only 3.0 MB free, and the outputs need about 16.0 MB")
