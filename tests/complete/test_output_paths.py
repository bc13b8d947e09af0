"""Every command that writes, given each kind of bad output path (docs/bad-inputs.md, "Output
paths"): exit 2, at most 3 lines on stderr and no traceback, and the folder around the outputs
exactly as it was. Each row of that table names its kind; every kind is tried on every command it
applies to."""
import os
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO
from tests.reconstruct.test_publish import tree

#: Kinds of bad output path, as the table's first column names them.
KINDS = {
    "folder": "An output file that is a folder (`--force` or not)",
    "file": "An output folder that is a file",
    "parent-file": "An output inside a file",
    "missing": "An output in a folder that does not exist",
    "unwritable": "An output folder that cannot be written",
    "one-file": "Two outputs that are one file (a link)",
    "exists": "An output file that exists, without `--force`",
    "input": "An output that is a file the command reads (`--force` or not)",  # test_predictions_never_overwrite...
}


def _main(command: str):
    import importlib

    module = {"sc-reconstruct": "complete.cli.reconstruct", "sc-render": "viz.cli", "sc-datagen": "complete.cli.datagen",
              "sc-train": "complete.cli.train", "sc-predict": "complete.cli.predict", "sc-eval": "complete.cli.evaluate",
              "sc-calibrate": "complete.cli.calibrate"}[command]
    return importlib.import_module(module).main


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, scan_frames, dataset, random_weights):
    """What the commands read: a scan, a mesh, a split, weights and a prediction folder."""
    from complete.cli.predict import main as predict
    from tests.reconstruct.layouts import write_scan
    from viz.export import write_mesh
    from viz.mesh import Mesh

    root = tmp_path_factory.mktemp("inputs")
    scan = write_scan(root, scan_frames[:8])
    mesh = root / "box.ply"
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    write_mesh(Mesh(vertices, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32),
                    np.full((4, 3), 128, np.uint8)), mesh)
    pred = root / "pred"
    assert predict(["--split-dir", str(dataset[0] / "val"), "--out-dir", str(pred), "--method", "input",
                    "--no-mesh"]) == 0
    return {"scan": scan, "mesh": mesh, "split": dataset[0] / "val", "data": dataset[0], "weights": random_weights,
            "pred": pred}


def _argv(command: str, out: str, inputs: dict, second: str | None = None) -> list[str]:
    """The command's arguments with ``out`` as its (first) output path; ``second`` another output."""
    if command == "sc-reconstruct":
        return ["--rgbd", str(inputs["scan"]), "--no-complete", "--out", out] + (
            ["--snapshot", second] if second else [])
    if command == "sc-render":
        return [str(inputs["mesh"]), "--out", out, "--size", "40x30"]
    if command == "sc-datagen":
        return ["--out-dir", out, "--scenes", "1", "--preset", "small"]
    if command == "sc-datagen --preview":
        return ["--preview", "3", "--out", out, "--preset", "small"]
    if command == "sc-train":
        return ["--data", str(inputs["data"]), "--out-dir", out, "--recipe", "procedural", "--level", "2", "--preset",
                "tiny", "--steps", "1", "--crop", "16", "16", "16", "--val-crops", "1"]
    if command == "sc-predict":
        return ["--split-dir", str(inputs["split"]), "--out-dir", out, "--method", "input", "--no-mesh"]
    if command == "sc-eval":
        return ["--pred", str(inputs["pred"]), "--split-dir", str(inputs["split"]), "--report", out]
    if command == "sc-calibrate":
        return ["--weights", out, "--split-dir", str(inputs["split"])]
    raise KeyError(command)


FILE_OUTPUTS = {"sc-reconstruct": "m.ply", "sc-render": "v.png", "sc-datagen --preview": "p.png", "sc-eval": "report"}
FOLDER_OUTPUTS = {"sc-datagen": ("data", "manifest.json"), "sc-train": ("run", "level2.json"),
                  "sc-predict": ("pred", "prediction.json")}


def _cases():
    for command in FILE_OUTPUTS:
        for kind in ("folder", "parent-file", "missing", "unwritable", "exists"):
            yield command, kind
    yield "sc-reconstruct", "file"  # --save-grids
    yield "sc-reconstruct", "one-file"
    yield "sc-render", "one-file"
    for command in FOLDER_OUTPUTS:
        for kind in ("folder", "file", "parent-file", "unwritable"):
            yield command, kind
    yield "sc-calibrate", "folder"  # it rewrites the weights' level0.json


def _setup(command: str, kind: str, work: Path, inputs: dict) -> tuple[list[str], str]:
    """The arguments of ``command`` with an output path of ``kind`` under ``work``, and what the
    error line says."""
    main_name = command.split()[0]
    if command in FILE_OUTPUTS:
        name = FILE_OUTPUTS[command]
        real = name + ".json" if command == "sc-eval" else name  # sc-eval writes PREFIX.json and PREFIX.md
        if kind == "folder":
            (work / real).mkdir()
            return _argv(command, str(work / name), inputs) + ["--force"], "is a folder, and a file goes here"
        if kind == "parent-file":
            (work / "f").write_text("a file")
            return _argv(command, str(work / "f" / name), inputs), "is a file, so"
        if kind == "missing":
            return _argv(command, str(work / "no" / name), inputs), "does not exist"
        if kind == "unwritable":
            return _argv(command, f"/proc/{name}", inputs), "cannot write the outputs here"
        if kind == "exists":
            (work / real).write_text("keep me")
            return _argv(command, str(work / name), inputs), "already exists; pass --force"
        if kind == "file":  # sc-reconstruct --save-grids FILE
            (work / "g").write_text("a file")
            return (_argv(command, str(work / "m.ply"), inputs) + ["--save-grids", str(work / "g"), "--force"],
                    "is a file, and a folder goes here")
        if kind == "one-file":
            (work / "m.ply").write_text("keep me")
            if command == "sc-reconstruct":
                os.symlink(work / "m.ply", work / "s.png")
                return _argv(command, str(work / "m.ply"), inputs, str(work / "s.png")) + ["--force"], "are one file"
            os.symlink(work / "v.png", work / "v.png.json")
            (work / "v.png").write_text("keep me")
            return _argv(command, str(work / "v.png"), inputs) + ["--force"], "are one file"
    if command == "sc-calibrate":
        import shutil

        shutil.copytree(inputs["weights"], work / "w")
        (work / "w" / "level0.json").unlink()
        (work / "w" / "level0.json").mkdir()
        return _argv(command, str(work / "w"), inputs), "is a folder, and a file goes here"
    folder, inner = FOLDER_OUTPUTS[command]
    if kind == "folder":
        (work / folder / inner).mkdir(parents=True)
        return _argv(command, str(work / folder), inputs) + (["--force"] if command == "sc-predict" else []), \
            "is a folder, and a file goes here"
    if kind == "file":
        (work / folder).write_text("a file")
        return _argv(command, str(work / folder), inputs), "is a file, and a folder goes here"
    if kind == "parent-file":
        (work / "f").write_text("a file")
        return _argv(command, str(work / "f" / folder), inputs), "is a file, so"
    if kind == "unwritable":
        return _argv(command, f"/proc/{folder}", inputs), "cannot write the outputs here"
    raise KeyError((main_name, kind))


@pytest.mark.parametrize("command, kind", list(_cases()), ids=[f"{c}-{k}" for c, k in _cases()])
def test_a_bad_output_path_exits_2_and_leaves_everything_as_it_was(command, kind, inputs, tmp_path, capsys):
    if kind == "unwritable" and not Path("/proc/self").is_dir():
        pytest.skip("no /proc here (nobody, root included, creates files in it)")
    work = tmp_path / "work"
    work.mkdir()
    argv, says = _setup(command, kind, work, inputs)
    before, inputs_before = tree(work), tree(inputs["data"])
    assert _main(command.split()[0])(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert 1 <= len(err) <= 3 and not any("Traceback" in line for line in err), err
    assert says in err[-1] and err[-1].startswith(f"{command.split()[0]}: error:"), err
    assert tree(work) == before and tree(inputs["data"]) == inputs_before


def test_the_table_names_every_kind():
    text = (REPO / "docs" / "bad-inputs.md").read_text()
    section = text.split("## Output paths", 1)[1]
    rows = [line.split("|")[1].strip() for line in section.splitlines() if line.startswith("| ") and "---" not in line]
    assert sorted(rows[1:]) == sorted(KINDS.values())  # after the header row


def test_predictions_never_overwrite_the_split_they_read(inputs, tmp_path, capsys):
    """``sc-predict --out-dir`` the split's own folder, with ``--force``: refused, the shards kept."""
    import shutil

    split = tmp_path / "split"
    shutil.copytree(inputs["split"], split)
    before = tree(split)
    assert _main("sc-predict")(["--split-dir", str(split), "--out-dir", str(split), "--method", "input", "--no-mesh",
                                "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "which this command reads" in err[0], err
    assert tree(split) == before
