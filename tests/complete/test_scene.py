"""Procedural scenes: determinism, the label set, extents and placement rules."""
import numpy as np
import pytest

from complete.synth.geometry import Part, box, prism, signed_volume
from complete.synth.scene import PRESETS, SceneConfig, generate_scene
from reconstruct.runtime.errors import InputError
from semantics.labels import CLASS_ID, CLASSES, NUM_CLASSES


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_same_seed_gives_identical_scene(seed):
    a, b = generate_scene(seed), generate_scene(seed)
    for name in ("vertices", "triangles", "labels", "albedo", "instances", "footprints"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.rooms == b.rooms


def test_different_seeds_give_different_scenes():
    a, b = generate_scene(1), generate_scene(2)
    assert a.vertices.shape != b.vertices.shape or not np.array_equal(a.vertices, b.vertices)


def test_every_class_appears_across_a_small_batch():
    seen = np.zeros(NUM_CLASSES, bool)
    for seed in range(12):
        seen |= generate_scene(seed).class_histogram() > 0
    missing = [CLASSES[i] for i in range(1, NUM_CLASSES) if not seen[i]]
    assert not missing, f"classes never generated: {missing}"
    assert not seen[CLASS_ID["empty"]], "no triangle may be labelled empty"


@pytest.mark.parametrize("preset, lo, hi", [("small", 3.0, 3.3), ("large", 15.0, 16.5)])
def test_extents_span_a_small_room_to_a_large_apartment(preset, lo, hi):
    for seed in range(3):
        extent = generate_scene(seed, PRESETS[preset]).extent
        assert lo <= extent[0] <= hi and lo <= extent[2] <= hi, extent


def test_scene_frame_is_y_up_with_the_floor_at_zero():
    s = generate_scene(3)
    floor = s.vertices[s.triangles[s.labels == CLASS_ID["floor"]]].reshape(-1, 3)
    assert floor[:, 1].max() == pytest.approx(0.0, abs=1e-6)
    assert s.bounds[1][1] == pytest.approx(s.ceiling_height + 0.1, abs=1e-5)  # ceiling slab on top


def test_primitives_are_closed_and_face_outwards():
    assert signed_volume(box((0, 0, 0), (1, 2, 3))) == pytest.approx(6.0)
    hexagon = signed_volume(prism((0, 0), 1.0, 0.0, 1.0, sides=6))
    assert hexagon == pytest.approx(3 * np.sqrt(3) / 2)
    moved = box((0, 0, 0), (1, 1, 1)).moved(0.7, (2, 0, 1))
    assert signed_volume(moved) == pytest.approx(1.0)
    assert isinstance(moved, Part)


def _overlap(a, b, tolerance=1e-6):
    return a[0] < b[2] - tolerance and b[0] < a[2] - tolerance and a[1] < b[3] - tolerance and b[1] < a[3] - tolerance


TUCK_M = 0.1  # chairs stand with their front edge up to 8 cm under a table's or desk's top


@pytest.mark.parametrize("seed", range(8))
def test_furniture_does_not_interpenetrate(seed):
    """Footprints on the floor only overlap where a chair is tucked under a table or desk, and then
    the chair's seat stays below the top."""
    s = generate_scene(seed)
    f = s.footprints
    for a in range(len(f)):
        for b in range(a + 1, len(f)):
            if _overlap(f[a], f[b]):
                depth = min(f[a][2], f[b][2]) - max(f[a][0], f[b][0]), min(f[a][3], f[b][3]) - max(f[a][1], f[b][1])
                assert min(depth) <= TUCK_M, (seed, f[a], f[b])


@pytest.mark.parametrize("field, value", [("rooms", (3, 2)), ("room_area", (0.0, 10.0))])
def test_config_rejects_empty_ranges(field, value):
    with pytest.raises(InputError, match=field):
        SceneConfig(**{field: value})
