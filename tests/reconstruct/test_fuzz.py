"""Property-based tests of every reader and parser: whatever bytes arrive, the toolkit's
InputError comes out, never another exception.

Inputs: random bytes, truncated valid files, wrong numbers of values, NaN and Inf, huge numbers
and huge image dimensions. Fixed seed (``derandomize``) and a bounded number of examples, so CI
runs the same cases every time, in a few seconds.
"""
import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reconstruct.readers import (image_size, load_frames, read_color, read_depth_png, read_pinhole_json,
                                 read_trajectory_log)
from reconstruct.readers.text_files import load_intrinsics, load_matrix
from reconstruct.readers.tum_association import read_tum_list
from reconstruct.runtime.errors import InputError
from reconstruct.types import check_pose

#: Examples per property: a bounded number, so that fuzzing stays a quick test.
EXAMPLES = 40
FUZZ = settings(derandomize=True, max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10 ** 30, 10 ** 30),
    st.sampled_from([0.0, 1.0, -1.0, 525.0, 319.5, 1e308, -1e308, 1e-320]),
)
TOKENS = st.one_of(NUMBERS.map(repr), st.sampled_from(["nan", "inf", "-inf", "1e999", "0x10", "", "#", "a", "1,2",
                                                       "\x00", "1.2.3", "--1", "\u00e9"]))


def _line(tokens):
    return " ".join(tokens)


#: Text made of number-like lines: right and wrong counts of values, NaN, Inf, junk tokens.
NUMBER_TEXT = st.lists(st.lists(TOKENS, max_size=20).map(_line), max_size=12).map("\n".join)


def _valid_matrix_text(rows: int, cols: int):
    return st.lists(st.lists(NUMBERS.map(repr), min_size=cols, max_size=cols).map(_line),
                    min_size=rows, max_size=rows).map("\n".join)


def _truncated(valid: bytes):
    return st.integers(0, len(valid)).map(lambda n: valid[:n])


def _content(valid: bytes, text=NUMBER_TEXT):
    """Random bytes, a valid file cut short, or number-like text."""
    return st.one_of(st.binary(max_size=300), _truncated(valid), text.map(str.encode))


def _only_input_errors(call):
    """Run ``call``; an InputError is the expected answer to bad input, anything else fails."""
    try:
        return call()
    except InputError as err:
        assert "\n" not in str(err), "messages are one line"
        return None


def _input_error(call) -> InputError:
    """Run ``call``, which must fail with a one-line InputError; return it."""
    with pytest.raises(InputError) as error:
        call()
    assert "\n" not in str(error.value), "messages are one line"
    return error.value


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


K_TEXT = b"525 0 319.5\n0 525 239.5\n0 0 1\n"
POSE_TEXT = b"1 0 0 0.5\n0 1 0 1.5\n0 0 1 -2\n0 0 0 1\n"


@FUZZ
@given(data=st.one_of(_content(K_TEXT), _valid_matrix_text(3, 3).map(str.encode)),
       size=st.tuples(st.integers(-5, 10 ** 9), st.integers(-5, 10 ** 9)))
def test_intrinsics_file(folder, data, size):
    path = folder / "K.txt"
    path.write_bytes(data)
    k = _only_input_errors(lambda: load_intrinsics(path, *size))
    if k is not None:
        assert np.all(np.isfinite(k.matrix)) and k.fx > 0 and 0 < k.width * k.height
        assert -0.5 <= k.cx <= k.width - 0.5 and -0.5 <= k.cy <= k.height - 0.5


@FUZZ
@given(data=st.one_of(_content(POSE_TEXT), _valid_matrix_text(4, 4).map(str.encode)))
def test_pose_file(folder, data):
    path = folder / "frame-000000.pose.txt"
    path.write_bytes(data)
    pose = _only_input_errors(lambda: check_pose(load_matrix(path, (4, 4), "pose"), str(path)))
    if pose is not None:
        np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-3)


LOG_TEXT = b"0 0 1\n" + POSE_TEXT + b"1 1 2\n" + POSE_TEXT


@FUZZ
@given(data=_content(LOG_TEXT, st.lists(st.one_of(NUMBER_TEXT, _valid_matrix_text(4, 4).map(lambda m: "0 0 1\n" + m)),
                                        max_size=4).map("\n".join)))
def test_trajectory_log(folder, data):
    path = folder / "trajectory.log"
    path.write_bytes(data)
    poses = _only_input_errors(lambda: read_trajectory_log(path))
    for pose in poses or []:
        assert np.all(np.isfinite(pose))


TUM_LIST = b"# timestamp filename\n1305031102.175304 rgb/1305031102.175304.png\n1305031102.211214 rgb/x.png\n"


@FUZZ
@given(data=_content(TUM_LIST))
def test_tum_list(folder, data):
    path = folder / "rgb.txt"
    path.write_bytes(data)
    rows = _only_input_errors(lambda: read_tum_list(path))
    for t, _ in rows or []:
        assert np.isfinite(t)


# Whole, these three lists pair depth/a.png with rgb/1305031102.175304.png and the first pose.
TUM_GT = b"1305031102.18 1.3 0.6 1.6 0.6 0.6 -0.3 -0.3\n1305031102.2 1.3 0.6 1.6 0.6 0.6 -0.3 -0.3\n"
TUM_DEPTH = b"1305031102.18 depth/a.png\n"


def _write_tum(root: Path, rgb: bytes, depth: bytes, groundtruth: bytes) -> Path:
    root.mkdir(exist_ok=True)
    for name, data in (("rgb.txt", rgb), ("depth.txt", depth), ("groundtruth.txt", groundtruth)):
        (root / name).write_bytes(data)
    return root


@FUZZ
@given(rgb=_content(TUM_LIST), depth=_content(TUM_DEPTH), groundtruth=_content(TUM_GT))
def test_tum_sequence(folder, rgb, depth, groundtruth):
    """The folder holds the three lists and no images: whatever the lists say, an InputError."""
    root = _write_tum(folder / "tum", rgb, depth, groundtruth)
    _input_error(lambda: load_frames(root, format="tum", workers=0))


def test_tum_lists_that_pair_still_need_their_images(tmp_path):
    """The fuzzed lists' valid originals get past every check of the lists, to the missing image."""
    root = _write_tum(tmp_path, TUM_LIST, TUM_DEPTH, TUM_GT)
    error = _input_error(lambda: load_frames(root, format="tum", workers=0))
    assert str(error) == f"{root / 'depth' / 'a.png'}: image file is missing"


PINHOLE = json.dumps({"width": 640, "height": 480, "intrinsic_matrix": [525, 0, 0, 0, 525, 0, 319.5, 239.5, 1]})
JSON_VALUES = st.one_of(st.none(), st.booleans(), NUMBERS, st.text(max_size=5), st.lists(NUMBERS, max_size=12),
                        st.lists(st.lists(NUMBERS, max_size=3), max_size=3), st.dictionaries(st.text(max_size=3), NUMBERS,
                                                                                            max_size=2))
PINHOLE_LIKE = st.fixed_dictionaries({}, optional={"width": JSON_VALUES, "height": JSON_VALUES,
                                                   "intrinsic_matrix": JSON_VALUES})


@FUZZ
@given(data=st.one_of(_content(PINHOLE.encode()), PINHOLE_LIKE.map(lambda d: json.dumps(d).encode())))
def test_pinhole_json(folder, data):
    path = folder / "intrinsic.json"
    path.write_bytes(data)
    _only_input_errors(lambda: read_pinhole_json(path, 640, 480))


def _png(width: int, height: int, bit_depth: int = 16, color_type: int = 0, pixels: bytes = b"") -> bytes:
    """A PNG file with the given header and (possibly wrong) pixel data."""
    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(pixels)) + chunk(b"IEND", b"")


VALID_DEPTH = _png(4, 3, pixels=b"".join(b"\x00" + bytes(8) for _ in range(3)))
HEADERS = st.builds(_png, st.integers(0, 2 ** 31 - 1), st.integers(0, 2 ** 31 - 1), st.sampled_from([1, 8, 16, 3]),
                    st.sampled_from([0, 2, 4, 6, 3, 5]), st.binary(max_size=64))


@FUZZ
@given(data=st.one_of(st.binary(max_size=300), _truncated(VALID_DEPTH), HEADERS))
def test_image_header(folder, data):
    path = folder / "header.png"
    path.write_bytes(data)
    size = _only_input_errors(lambda: image_size(path))
    if size is not None:
        assert 0 < size[0] * size[1] <= 50_000_000


@FUZZ
@given(data=st.one_of(st.binary(max_size=300), _truncated(VALID_DEPTH), HEADERS), color=st.booleans())
def test_image_decoding(folder, data, color):
    path = folder / "image.png"
    path.write_bytes(data)
    image = _only_input_errors(lambda: read_color(path) if color else read_depth_png(path))
    if image is not None:
        assert image.dtype == (np.uint8 if color else np.uint16)


@FUZZ
@given(data=st.binary(min_size=1, max_size=300))
def test_jpeg_header(folder, data):
    path = folder / "color.jpg"
    path.write_bytes(b"\xff\xd8\xff" + data)
    _only_input_errors(lambda: image_size(path))
