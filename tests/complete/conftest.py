"""Small procedural scenes for the data-generation tests."""
import pytest

from complete.synth.pairs import DataConfig
from complete.synth.scan import ScanConfig, SensorConfig
from complete.synth.scene import PRESETS


def small_config() -> DataConfig:
    """A 3 x 3 m room scanned at 320x240: fast, and still every stage of the real pipeline."""
    return DataConfig(scene=PRESETS["small"], scan=ScanConfig(sensor=SensorConfig(width=320, height=240)))


@pytest.fixture(scope="session")
def small_pair():
    from complete.synth.pairs import make_pair

    return make_pair(7, small_config())


@pytest.fixture(scope="session")
def two_room_pair():
    from complete.synth.pairs import make_pair

    config = small_config()
    config.scene = PRESETS["two-room"]
    return make_pair(11, config)


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    """A tiny sc-datagen dataset of small rooms: train (2 scenes, base seed 3), val (1, seed 4) and
    test (1, seed 5) folders under one root; returns (root, {split: manifest})."""
    from complete.synth.datagen import generate

    root = tmp_path_factory.mktemp("dataset")
    manifests = {split: generate(root / split, n, base_seed=seed, split=split, config=small_config())
                 for split, n, seed in (("train", 2, 3), ("val", 1, 4), ("test", 1, 5))}
    return root, manifests


@pytest.fixture(scope="session")
def split(dataset):
    """The dataset fixture's two-scene train split (whole volumes, like a test split), read as
    ``sc-predict`` and ``sc-eval`` read one."""
    from complete.data.splits import read_split

    root, _ = dataset
    return read_split(root / "train")


@pytest.fixture(scope="session")
def random_weights(tmp_path_factory):
    """A 3-level tiny-preset model with random weights (they complete nonsense, but all of it)."""
    import torch

    from complete.network.checkpoints import save_level
    from complete.network.level import LevelNet, preset

    folder = tmp_path_factory.mktemp("weights")
    torch.manual_seed(0)
    for level in range(3):
        net = LevelNet(preset("tiny", level))
        for p in net.parameters():
            torch.nn.init.normal_(p, std=0.3)
        save_level(net, folder)
    return folder


@pytest.fixture
def random_package_weights(random_weights, monkeypatch):
    """Random weights (:func:`random_weights`) in place of the package's weights folder
    (complete.network.shipped.SHIPPED points there), for tests of what a default run does."""
    monkeypatch.setattr("complete.network.shipped.SHIPPED", random_weights)
    return random_weights
