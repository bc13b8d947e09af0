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
