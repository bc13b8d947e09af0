"""Semantic metrics against a hand-computed confusion matrix."""
import numpy as np
import pytest

from semantics.labels import CLASS_ID
from semantics.metrics import confusion, summary
from semantics.weights import class_weights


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
