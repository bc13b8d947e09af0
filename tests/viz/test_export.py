"""Reading meshes back: PLY keeps per-vertex labels and observed flags, other formats keep geometry
and colour; the numbers that go with a mesh."""
import numpy as np
import pytest

from reconstruct.runtime.errors import InputError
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


@pytest.mark.parametrize("prop, value, match", [("label", 40, "class ids"), ("observed", 2, "'observed' must be 0")],
                         ids=["labels outside the label set", "observed flags other than 0 and 1"])
def test_vertex_properties_out_of_range_are_refused(tmp_path, prop, value, match):
    import trimesh

    room = labelled_room()
    tm = trimesh.Trimesh(room.vertices, room.faces, process=False)
    tm.vertex_attributes[prop] = np.full(len(room.vertices), value, np.uint8)
    path = tmp_path / "bad.ply"
    path.write_bytes(tm.export(file_type="ply"))
    with pytest.raises(InputError, match=match):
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


def _completed_room() -> Mesh:
    """The labelled room with its first 40 vertices completed (observed False)."""
    room = labelled_room()
    observed = np.ones(len(room.vertices), bool)
    observed[:40] = False
    return Mesh(room.vertices, room.faces, room.colors, room.labels, observed)


def test_ply_keeps_the_observed_flags_and_other_formats_drop_them(tmp_path):
    room = _completed_room()
    path = write_mesh(room, tmp_path / "room.ply")
    header = path.read_bytes()[:600]
    assert b"property uchar label" in header and b"property uchar observed" in header
    back = read_mesh(path)
    np.testing.assert_array_equal(back.observed, room.observed)
    np.testing.assert_array_equal(back.labels, room.labels)
    for suffix in (".obj", ".glb"):
        assert read_mesh(write_mesh(room, tmp_path / f"room{suffix}")).observed is None
    assert read_mesh(write_mesh(labelled_room(), tmp_path / "fused.ply")).observed is None


def test_mesh_stats_give_completed_and_observed_area_and_area_per_class():
    """Two right triangles of 0.5 m^2: one with all three vertices completed (completed area), one
    with a single observed vertex (observed area); a face's class is its corners' majority."""
    from semantics.labels import CLASS_ID

    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 0, 1]], np.float32)
    faces = np.array([[0, 1, 2], [3, 4, 5]], np.int32)
    labels = np.array([CLASS_ID["wall"]] * 3 + [CLASS_ID["floor"], CLASS_ID["floor"], CLASS_ID["wall"]], np.uint8)
    observed = np.array([False, False, False, True, False, False])
    stats = mesh_stats(Mesh(vertices, faces, None, labels, observed))
    assert stats["area_m2"] == pytest.approx(1.0)
    assert stats["completed_area_m2"] == pytest.approx(0.5) and stats["observed_area_m2"] == pytest.approx(0.5)
    assert stats["label_area_m2"]["wall"] == pytest.approx(0.5) and stats["label_area_m2"]["floor"] == pytest.approx(0.5)
    assert sum(stats["label_area_m2"].values()) == pytest.approx(1.0)
    assert "50% completed" in describe_mesh(stats)
    assert "completed_area_m2" not in mesh_stats(Mesh(vertices, faces, None, labels))
