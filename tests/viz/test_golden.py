"""The golden comparison itself: tolerance by fraction of pixels, update, and failure artifacts."""
import numpy as np
import pytest

from tests.viz import golden
from tests.viz.golden import MAX_DIFFERING_FRACTION, PIXEL_THRESHOLD, check_golden


@pytest.fixture
def folders(tmp_path, monkeypatch):
    monkeypatch.setattr(golden, "GOLDENS", tmp_path / "goldens")
    monkeypatch.setattr(golden, "ARTIFACTS", tmp_path / "artifacts")
    return tmp_path


def test_update_writes_and_small_differences_pass(folders):
    image = np.full((100, 100, 3), 128, np.uint8)
    check_golden(image, "g", update=True)
    assert (folders / "goldens" / "g.png").is_file()
    near = image.copy()
    near[...] += PIXEL_THRESHOLD  # every pixel within the threshold
    far = image.copy()
    far.reshape(-1, 3)[: int(MAX_DIFFERING_FRACTION * 100 * 100)] = 0  # just the allowed fraction
    check_golden(near, "g", update=False)
    check_golden(far, "g", update=False)
    assert not (folders / "artifacts").exists()


def test_a_mismatch_fails_and_leaves_actual_expected_and_diff(folders):
    image = np.full((100, 100, 3), 128, np.uint8)
    check_golden(image, "g", update=True)
    changed = image.copy()
    changed[:10] = 0  # 10% of the pixels
    with pytest.raises(pytest.fail.Exception, match="10.00% of pixels differ"):
        check_golden(changed, "g", update=False)
    names = sorted(p.name for p in (folders / "artifacts" / "goldens").iterdir())
    assert names == ["g-actual.png", "g-diff.png", "g-expected.png"]


def test_a_missing_golden_says_how_to_make_it(folders):
    with pytest.raises(pytest.fail.Exception, match="--update-goldens"):
        check_golden(np.zeros((2, 2, 3), np.uint8), "absent", update=False)
