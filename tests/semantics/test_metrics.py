"""Semantic metrics against a hand-computed confusion matrix."""
import numpy as np
import pytest

from semantics.class_weights import class_weights
from semantics.labels import CLASS_ID
from semantics.metrics import SEMANTIC_SETS, confusion, semantic_confusions, semantic_masks, summary


def test_confusion_accuracy_and_iou_by_hand():
    wall, floor, chair = CLASS_ID["wall"], CLASS_ID["floor"], CLASS_ID["chair"]
    target = np.array([wall, wall, wall, wall, floor, floor, chair, 0])
    pred = np.array([wall, wall, wall, floor, floor, chair, chair, wall])
    conf = confusion(pred, target)
    assert conf[wall, wall] == 3 and conf[wall, floor] == 1 and conf[0, wall] == 1
    s = summary(conf)
    c = s["classes"]
    assert c["wall"]["accuracy"] == pytest.approx(3 / 4)
    assert c["floor"]["accuracy"] == pytest.approx(1 / 2)
    assert c["chair"]["accuracy"] == pytest.approx(1.0)
    # IoU: wall 3 / (4 + 4 - 3) (the empty voxel predicted wall counts), floor 1 / (2 + 2 - 1), chair 1 / (1 + 2 - 1)
    assert c["wall"]["iou"] == pytest.approx(3 / 5)
    assert c["floor"]["iou"] == pytest.approx(1 / 3)
    assert c["chair"]["iou"] == pytest.approx(1 / 2)
    assert np.isnan(c["bed"]["accuracy"])  # absent: left out of the averages
    assert s["class_avg_accuracy"] == pytest.approx((3 / 4 + 1 / 2 + 1) / 3)
    assert s["class_avg_iou"] == pytest.approx((3 / 5 + 1 / 3 + 1 / 2) / 3)


def test_confusion_respects_the_mask():
    target = np.array([1, 2, 3])
    pred = np.array([1, 1, 1])
    conf = confusion(pred, target, np.array([True, False, False]))
    assert conf.sum() == 1 and conf[1, 1] == 1


def test_class_weights_are_structural_to_objects_one_to_ten():
    w = class_weights()
    assert w[CLASS_ID["wall"]] == w[CLASS_ID["floor"]] == w[CLASS_ID["ceiling"]] == 1
    assert w[CLASS_ID["chair"]] == w[CLASS_ID["objects"]] == w[CLASS_ID["window"]] == 10
    assert len(w) == 12


def test_panes_can_be_weighted_as_the_walls_they_sit_in():
    w = class_weights(panes=1.0)
    assert w[CLASS_ID["window"]] == w[CLASS_ID["tv"]] == w[CLASS_ID["wall"]] == 1
    assert w[CLASS_ID["chair"]] == w[CLASS_ID["sofa"]] == 10 and w[CLASS_ID["empty"]] == 1


# -- the vis and int voxel sets (Table 3) ------------------------------------------------------------
def _six_voxels():
    """Six voxels along x: target surface at 0, 1, 2, 5 (1.5 itself is not below 1.5), observed
    at 0, 1, 3, 4; predicted surface at 0, 2, 3, 4, 5."""
    wall, floor, chair = CLASS_ID["wall"], CLASS_ID["floor"], CLASS_ID["chair"]
    column = lambda values, dtype: np.array(values, dtype).reshape(6, 1, 1)  # noqa: E731
    target_tdf = column([0.5, 1.0, 1.4, 1.5, 3.0, 0.2], np.float32)
    known = column([True, True, False, True, True, False], bool)
    pred_tdf = column([0.2, 2.0, 1.0, 0.5, 0.5, 1.49], np.float32)
    target_labels = column([wall, wall, chair, wall, 0, chair], np.uint8)
    pred_labels = column([wall, floor, chair, wall, wall, floor], np.uint8)
    return pred_labels, pred_tdf, target_labels, target_tdf, known


def test_vis_and_int_are_the_right_voxel_sets():
    _, pred_tdf, _, target_tdf, known = _six_voxels()
    masks = semantic_masks(pred_tdf, target_tdf, known)
    assert set(masks) == set(SEMANTIC_SETS) == {"vis", "int"}
    assert masks["vis"].ravel().tolist() == [True, True, False, False, False, False]  # target surface, observed
    assert masks["int"].ravel().tolist() == [True, False, True, False, False, True]  # surface in both


def test_vis_and_int_confusions_and_their_accuracy_and_iou_by_hand():
    wall, floor, chair = CLASS_ID["wall"], CLASS_ID["floor"], CLASS_ID["chair"]
    conf = semantic_confusions(*_six_voxels())
    # vis: voxel 0 wall -> wall, voxel 1 wall -> floor
    expected = np.zeros((12, 12), np.int64)
    expected[wall, wall] = expected[wall, floor] = 1
    np.testing.assert_array_equal(conf["vis"], expected)
    vis = summary(conf["vis"])
    assert vis["classes"]["wall"]["accuracy"] == pytest.approx(1 / 2)
    assert vis["classes"]["wall"]["iou"] == pytest.approx(1 / (2 + 1 - 1))
    assert np.isnan(vis["classes"]["floor"]["accuracy"])  # predicted, but not in the target: left out
    assert vis["class_avg_accuracy"] == pytest.approx(1 / 2) and vis["voxels"] == 2
    # int: voxel 0 wall -> wall, voxel 2 chair -> chair, voxel 5 chair -> floor
    expected = np.zeros((12, 12), np.int64)
    expected[wall, wall] = expected[chair, chair] = expected[chair, floor] = 1
    np.testing.assert_array_equal(conf["int"], expected)
    s = summary(conf["int"])
    assert s["classes"]["wall"]["accuracy"] == pytest.approx(1.0) and s["classes"]["wall"]["iou"] == pytest.approx(1.0)
    assert s["classes"]["chair"]["accuracy"] == pytest.approx(1 / 2)
    assert s["classes"]["chair"]["iou"] == pytest.approx(1 / (2 + 1 - 1))
    assert s["class_avg_accuracy"] == pytest.approx((1 + 1 / 2) / 2)
    assert s["class_avg_iou"] == pytest.approx((1 + 1 / 2) / 2)


def test_confusions_of_volumes_pool_by_adding():
    a = _six_voxels()
    b = tuple(x[::-1][:4] for x in a)  # another volume, of another size
    pooled = {n: semantic_confusions(*a)[n] + semantic_confusions(*b)[n] for n in SEMANTIC_SETS}
    together = semantic_confusions(*(np.concatenate([x, y]) for x, y in zip(a, b)))
    for n in SEMANTIC_SETS:
        np.testing.assert_array_equal(pooled[n], together[n])
