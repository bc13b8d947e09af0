"""Reading meshes back: PLY keeps per-vertex labels, other formats keep geometry and colour."""
import numpy as np
import pytest

from reconstruct.errors import InputError
from tests.viz.conftest import labelled_room
from viz.export import read_mesh, write_mesh
from viz.mesh import Mesh, describe_mesh, mesh_stats


def test_ply_round_trip_keeps_labels_colours_and_order(tmp_path):
    room = labelled_room()
    path = write_mesh(room, tmp_path / "room.ply")
    assert b"property uchar label" in path.read_bytes()[:600]
    back = read_mesh(path)
    np.testing.assert_array_equal(back.labels, room.labels)
    np.testing.assert_array_equal(back.colors, room.colors)
    np.testing.assert_array_equal(back.faces, room.faces)
    np.testing.assert_allclose(back.vertices, room.vertices)


@pytest.mark.parametrize("suffix", [".obj", ".glb"])
def test_other_formats_keep_geometry_and_colours(tmp_path, suffix):
    room = labelled_room()
    back = read_mesh(write_mesh(room, tmp_path / f"room{suffix}"))
    assert back.labels is None and back.colors is not None
    assert len(back.faces) == len(room.faces)
    np.testing.assert_allclose(back.bounds, room.bounds, atol=1e-5)


def test_unlabelled_ply_reads_without_labels(tmp_path):
    room = labelled_room()
    back = read_mesh(write_mesh(Mesh(room.vertices, room.faces, room.colors), tmp_path / "plain.ply"))
    assert back.labels is None


def test_labels_outside_the_label_set_are_refused(tmp_path):
    import trimesh

    room = labelled_room()
    tm = trimesh.Trimesh(room.vertices, room.faces, process=False)
    tm.vertex_attributes["label"] = np.full(len(room.vertices), 40, np.uint8)
    path = tmp_path / "bad.ply"
    path.write_bytes(tm.export(file_type="ply"))
    with pytest.raises(InputError, match="class ids"):
        read_mesh(path)


@pytest.mark.parametrize("content, match", [(None, "no such mesh file"), (b"ply\ngarbage", "cannot read"),
                                            (b"", "cannot read|no triangles")])
def test_bad_files_are_input_errors(tmp_path, content, match):
    path = tmp_path / "m.ply"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=match):
        read_mesh(path)


def test_mesh_stats_count_labels_per_class():
    room = labelled_room()
    stats = mesh_stats(room)
    assert stats["vertices"] == len(room.vertices) and stats["faces"] == len(room.faces)
    np.testing.assert_allclose(stats["extent"], room.bounds[1] - room.bounds[0], atol=1e-4)
    assert sum(stats["label_histogram"].values()) == len(room.vertices)
    assert stats["label_histogram"]["wall"] == 16 and stats["label_histogram"]["empty"] == 0
    line = describe_mesh(stats)
    assert f"{len(room.vertices)} vertices" in line and "box 4.10 x 2.70 x 3.10 m" in line and "wall" in line
    assert "label_histogram" not in mesh_stats(Mesh(room.vertices, room.faces))
