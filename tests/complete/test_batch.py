"""sc-reconstruct --rgbd-list without a cluster: what a batch refuses before any scan runs, and
each scan's request made from the batch's (complete.batch); none of it needs Dask."""
from pathlib import Path

import pytest

from complete.batch import BatchRequest, batch_jobs, read_list
from complete.cli.reconstruct import main as reconstruct_main
from complete.run import FrameSource, ScanRequest
from reconstruct.runtime.errors import InputError


def test_each_scan_is_the_batch_request_with_its_own_folder_and_outputs(tmp_path):
    (tmp_path / "list.txt").write_text("# two scans\nscans/office\n\n/data/lab  # absolute\n")
    template = ScanRequest(FrameSource(stride=2, max_frames=9), Path("scan.obj"), force=True)
    batch = BatchRequest(tmp_path / "list.txt", tmp_path / "out", template, mesh_format="obj", snapshots=True)
    jobs = batch_jobs(batch, read_list(batch.scans))
    assert [job.scan for job in jobs] == [str(tmp_path / "scans" / "office"), "/data/lab"]
    office = jobs[0].request
    assert office.frames == FrameSource(tmp_path / "scans" / "office", stride=2, max_frames=9)
    assert office.out == tmp_path / "out" / "office.obj" and office.snapshot == tmp_path / "out" / "office.png"
    assert office.force and office.config == template.config and template.frames.path is None  # the template is left as it was


def test_a_batch_request_refuses_one_scans_outputs(tmp_path):
    with pytest.raises(InputError, match="save_poses names one scan's output"):
        BatchRequest(tmp_path / "list.txt", tmp_path, ScanRequest(FrameSource(), Path("m.ply"), save_poses=Path("p.txt")))


@pytest.mark.parametrize("args, message", [
    (["--snapshot", "x.png"], "--snapshot names one scan's output"),
    (["--out", "x.ply"], "not --out"),
])
def test_a_batch_refuses_single_scan_outputs(tmp_path, capsys, args, message):
    (tmp_path / "list.txt").write_text("a\n")
    assert reconstruct_main(["--rgbd-list", str(tmp_path / "list.txt"), "--out-dir", str(tmp_path), *args]) == 2
    assert message in capsys.readouterr().err


def test_a_batch_refuses_two_scans_of_one_name(tmp_path, capsys):
    (tmp_path / "a" / "room").mkdir(parents=True)
    (tmp_path / "b" / "room").mkdir(parents=True)
    (tmp_path / "list.txt").write_text("a/room\nb/room\n")
    assert reconstruct_main(["--rgbd-list", str(tmp_path / "list.txt"), "--out-dir", str(tmp_path)]) == 2
    assert "two scans are named 'room'" in capsys.readouterr().err


def test_batch_options_without_a_list_are_refused(tmp_path, capsys):
    assert reconstruct_main(["--demo", "--out", str(tmp_path / "m.ply"), "--workers", "2"]) == 2
    assert "--workers run many scans: give them with --rgbd-list" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["", "# only a comment\n\n"], ids=["empty", "comments"])
def test_a_list_that_names_no_scan_is_refused(tmp_path, capsys, text):
    (tmp_path / "list.txt").write_text(text)
    assert reconstruct_main(["--rgbd-list", str(tmp_path / "list.txt"), "--out-dir", str(tmp_path)]) == 2
    assert "lists no scan folder (one per line expected)" in capsys.readouterr().err
    assert reconstruct_main(["--rgbd-list", str(tmp_path / "none.txt"), "--out-dir", str(tmp_path)]) == 2
    assert "none.txt: cannot read the list of scans" in capsys.readouterr().err


def test_the_engine_without_the_extra_exits_3(tmp_path, capsys, monkeypatch):
    import sys

    (tmp_path / "list.txt").write_text("a\n")
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed raises ImportError
    args = ["--rgbd-list", str(tmp_path / "list.txt"), "--out-dir", str(tmp_path), "--engine", "local"]
    assert reconstruct_main(args) == 3
    assert "missing dependency: the engine 'local' needs Dask distributed: pip install '.[cluster]'" in \
        capsys.readouterr().err
