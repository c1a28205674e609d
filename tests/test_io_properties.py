"""Property tests of the readers and the writer on hostile input (hypothesis).

Whatever bytes, TOML or CSV they are given, the readers raise only their documented errors
(DepthImageError, SequenceFormatError), never a traceback from deep inside OpenCV, tomllib, csv or
NumPy; the writer raises only ValueError for bad images and leaves no file behind when it does.
"""

from __future__ import annotations

import datetime
import math
import struct
import tempfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import tomli_w
from hypothesis import HealthCheck, assume, event, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from occlupose.camera import Camera, Intrinsics
from occlupose.errors import DepthImageError, SequenceFormatError
from occlupose.io import (
    GroundTruth,
    SequenceInfo,
    SequenceReader,
    SequenceWriter,
    read_depth_png,
    read_groundtruth,
    read_sequence_info,
)
from occlupose.joints import JOINT_NAMES, N_JOINTS

PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SHAPE = (5, 7)  # (H, W) of the reference PNG and of the cameras below


def _png_file(data: bytes, tmp: str) -> Path:
    path = Path(tmp) / "000000.png"
    path.write_bytes(data)
    return path


def _reference_png(seed: int) -> tuple[np.ndarray, bytes]:
    image = np.random.default_rng(seed).integers(0, 65536, size=SHAPE, dtype=np.uint16)
    ok, encoded = cv2.imencode(".png", image)
    assert ok
    return image, encoded.tobytes()


def _chunk(kind: bytes, payload: bytes) -> bytes:
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload) & 0xFFFFFFFF)


def _read_or_depth_error(data: bytes, expected_shape=None):
    """Read ``data`` as a depth PNG; returns the image or the DepthImageError (anything else propagates)."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            return read_depth_png(_png_file(data, tmp), expected_shape)
        except DepthImageError as exc:
            assert "000000.png" in str(exc)  # the message names the file
            return exc


# ----------------------------------------------------------------------------------- depth PNG
@PROPERTY
@given(data=st.binary(max_size=300), with_signature=st.booleans())
def test_random_bytes_as_depth_png_give_only_depth_image_error(data, with_signature):
    if with_signature:  # get past the signature check into the header and decoder
        data = b"\x89PNG\r\n\x1a\n" + data
    result = _read_or_depth_error(data)
    assert isinstance(result, DepthImageError)


_SIDE = st.one_of(st.integers(0, 20), st.integers(0, 2**31 - 1), st.integers(0, 2**32 - 1))


@PROPERTY
@given(width=_SIDE, height=_SIDE, bit_depth=st.sampled_from([16, 16, 16, 1, 8, 17]),
       colour_type=st.sampled_from([0, 0, 0, 2, 4, 7]),
       interlace=st.sampled_from([0, 0, 1, 2]),
       payload=st.one_of(st.binary(max_size=200), st.binary(max_size=200).map(zlib.compress)))
@example(width=100_000, height=100_000, bit_depth=16, colour_type=0, interlace=0, payload=b"")  # was cv2.error
def test_png_with_valid_checksums_and_random_header_and_data(width, height, bit_depth, colour_type, interlace, payload):
    """Structurally valid PNGs (right CRCs, IEND) with any header: caught by the checks or by the decoder."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, interlace)
    data = b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", payload) + _chunk(b"IEND", b"")
    result = _read_or_depth_error(data)
    if isinstance(result, np.ndarray):
        assert result.dtype == np.uint16 and result.shape == (height, width)


_MUTATION = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0.0, 1.0, exclude_max=True)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(1, 255)),
                                         min_size=1, max_size=4)),
    st.tuples(st.just("insert"), st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=8))),
    st.tuples(st.just("header"), st.tuples(st.integers(16, 28), st.integers(1, 255))),  # IHDR edited, CRC fixed
)


def _mutate(data: bytes, mutation) -> bytes:
    kind, arg = mutation
    if kind == "truncate":
        return data[: int(arg * len(data))]
    if kind == "flip":
        if not data:
            return data
        out = bytearray(data)
        for where, xor in arg:
            out[int(where * len(out))] ^= xor
        return bytes(out)
    if kind == "insert":
        where = int(arg[0] * len(data))
        return data[:where] + arg[1] + data[where:]
    where, xor = arg
    if len(data) < 33:
        return data
    out = bytearray(data)
    out[where] ^= xor
    out[29:33] = struct.pack(">I", zlib.crc32(bytes(out[12:29])) & 0xFFFFFFFF)
    return bytes(out)


@PROPERTY
@given(seed=st.integers(0, 3), mutations=st.lists(_MUTATION, min_size=1, max_size=3), check_shape=st.booleans())
def test_mutated_valid_png_gives_a_right_shaped_image_or_depth_image_error(seed, mutations, check_shape):
    image, data = _reference_png(seed)
    mutated = data
    for mutation in mutations:
        mutated = _mutate(mutated, mutation)
    result = _read_or_depth_error(mutated, SHAPE if check_shape else None)
    if isinstance(result, np.ndarray):
        assert result.dtype == np.uint16 and result.ndim == 2
        if check_shape:
            assert result.shape == SHAPE
    if mutated == data:
        np.testing.assert_array_equal(result, image)
    if len(mutated) < len(data) and mutated == data[: len(mutated)]:  # a plain truncation is always caught
        assert isinstance(result, DepthImageError)


# ----------------------------------------------------------------------------------- sequence.toml
_TEXT = st.text(st.characters(exclude_categories=("Cs",)), max_size=12)
_NUMBER = st.one_of(
    st.integers(),
    st.tuples(st.integers(15, 800), st.sampled_from([-1, 1])).map(lambda e: e[1] * 10 ** e[0]),  # beyond float range too
    st.floats(allow_nan=True, allow_infinity=True),
)
_SCALAR = st.one_of(
    st.booleans(),
    _NUMBER,
    _TEXT,
    st.sampled_from(["occlupose-sequence", "cam", "", "a/b", "..", "a\x00b"]),
    st.dates(),
    st.datetimes(timezones=st.none() | st.just(datetime.timezone.utc)),
    st.times(),
)
_VALUE = st.recursive(_SCALAR, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(_TEXT, inner, max_size=4),
                      max_leaves=12)
_MATRIX = st.lists(st.lists(st.floats(-2, 2) | st.integers(-2, 2), min_size=3, max_size=5), min_size=3, max_size=5)
_TOP_KEYS = ["format", "version", "fps", "frame_count", "cameras", "grid"]
_CAMERA_KEYS = ["name", "width", "height", "fx", "fy", "cx", "cy", "depth_scale", "T_world_camera", "distortion"]
_GRID_KEYS = ["min_m", "max_m", "resolution_m"]


def _valid_camera(name="cam"):
    return {"name": name, "width": SHAPE[1], "height": SHAPE[0], "fx": 10.0, "fy": 10.0, "cx": 3.0, "cy": 2.0,
            "depth_scale": 0.001, "T_world_camera": np.eye(4).tolist()}


def _valid_doc():
    return {"format": "occlupose-sequence", "version": 1, "fps": 30.0, "frame_count": 2, "cameras": [_valid_camera()],
            "grid": {"min_m": [0.0, 0.0, 0.0], "max_m": [1.0, 1.0, 1.0], "resolution_m": 0.1}}


@st.composite
def _near_valid_docs(draw):
    """The valid document with a few fields replaced by random values or removed."""
    doc = _valid_doc()
    if draw(st.booleans()):
        doc["cameras"].append(_valid_camera(draw(st.sampled_from(["cam", "cam2"]))))
    tables = {"top": (doc, _TOP_KEYS), "camera": (doc["cameras"][0], _CAMERA_KEYS), "grid": (doc["grid"], _GRID_KEYS)}
    for _ in range(draw(st.integers(1, 4))):
        table, keys = tables[draw(st.sampled_from(sorted(tables)))]  # a table replaced earlier is edited in vain
        key = draw(st.sampled_from(keys))
        action = draw(st.sampled_from(["value", "number", "matrix", "delete"]))
        if action == "delete":
            table.pop(key, None)
        else:
            table[key] = draw({"value": _VALUE, "number": _NUMBER, "matrix": _MATRIX}[action])
    return doc


_RANDOM_DOCS = st.dictionaries(st.sampled_from(_TOP_KEYS) | _TEXT, _VALUE, max_size=6)


@PROPERTY
@given(doc=st.one_of(_near_valid_docs(), _RANDOM_DOCS))
@example(doc=_valid_doc() | {"fps": 10**400})  # was OverflowError
@example(doc=_valid_doc() | {"grid": {"min_m": [0, 0, 0], "max_m": [1, 1, 1], "resolution_m": -(10**309)}})
def test_random_toml_documents_give_info_or_sequence_format_error(doc):
    text = tomli_w.dumps(doc)
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "sequence.toml").write_text(text, encoding="utf-8")
        try:
            info = read_sequence_info(tmp)
        except SequenceFormatError as exc:
            assert "sequence.toml" in str(exc)
            return
    assert isinstance(info, SequenceInfo)
    assert math.isfinite(info.fps) and info.fps > 0 and info.frame_count >= 0 and info.cameras
    assert len({c.name for c in info.cameras}) == len(info.cameras)
    assert all(isinstance(c, Camera) for c in info.cameras)


_TOML_PIECES = st.lists(st.sampled_from(list("abcfpsnmeorwidth_=[]{}.,\"'#\n 0123456789+-e:TZ")
                                        + ["fps", "cameras", "[[cameras]]", "inf", "nan", "\x00", "é"]), max_size=40)


@PROPERTY
@given(text=st.one_of(_TOML_PIECES.map("".join), st.text(max_size=80), st.binary(max_size=80)))
def test_random_text_as_sequence_toml_gives_only_sequence_format_error(text):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "sequence.toml"
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_bytes(text.encode("utf-8", "surrogatepass"))
        try:
            result = read_sequence_info(tmp)
        except SequenceFormatError:
            return
    assert isinstance(result, SequenceInfo)


# ----------------------------------------------------------------------------------- writer
_DTYPES = st.sampled_from([np.bool_, np.int8, np.uint8, np.int16, np.uint16, np.int32, np.int64, np.uint64,
                           np.float16, np.float32, np.float64, np.longdouble, np.complex64, "M8[s]", "m8[ms]", "U3"])
_SHAPES = st.one_of(st.just(SHAPE), st.just((3, 4)), hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=8))


@st.composite
def _valid_depth(draw, camera_shape):
    dtype = np.dtype(draw(st.sampled_from([np.float16, np.float32, np.float64])))
    return draw(hnp.arrays(dtype, camera_shape, elements=st.floats(0.0, 65.5, width=dtype.itemsize * 8)))


@st.composite
def _images(draw, camera_shape):
    if draw(st.integers(0, 2)) > 0:  # the camera's shape, float, values mostly fine: written or rejected for one pixel
        image = draw(_valid_depth(camera_shape))
        if draw(st.integers(0, 3)) == 0:
            where = draw(st.tuples(st.integers(0, camera_shape[0] - 1), st.integers(0, camera_shape[1] - 1)))
            image[where] = draw(st.sampled_from([math.nan, -math.inf, -0.001, 65.54]))
        return image
    dtype = np.dtype(draw(_DTYPES))
    shape = draw(_SHAPES)
    if dtype.kind == "f":  # depths that are fine, negative, non-finite or too far
        elements = st.floats(-1.0, 100.0, width=min(dtype.itemsize * 8, 64)) | st.sampled_from([0.0, math.nan, math.inf])
        return draw(hnp.arrays(dtype, shape, elements=elements))
    return draw(hnp.arrays(dtype, shape))


@PROPERTY
@given(image_a=_images(SHAPE), image_b=_images((3, 4)), as_bare_array=st.integers(0, 4).map(lambda k: k == 0))
def test_writer_raises_only_value_error_for_random_images_and_leaves_nothing(image_a, image_b, as_bare_array):
    cameras = (Camera("a", Intrinsics(10.0, 10.0, 3.0, 2.0, SHAPE[1], SHAPE[0])),
               Camera("b", Intrinsics(10.0, 10.0, 1.5, 1.0, 4, 3)))
    depth = image_a if as_bare_array else {"a": image_a, "b": image_b}
    before_a, before_b = image_a.copy(), image_b.copy()
    with tempfile.TemporaryDirectory() as tmp:
        writer = SequenceWriter(Path(tmp) / "seq", 30.0, cameras)
        try:
            index = writer.write_frame(depth)
        except ValueError:
            assert not list((Path(tmp) / "seq" / "depth").rglob("*.png"))  # a rejected frame leaves nothing
            index = None
            event("rejected")
        else:
            event("written")
            writer.close()
            frame = SequenceReader(Path(tmp) / "seq", strict=True).frame(0)
            for name, image in (("a", image_a), ("b", image_b)):
                written = image.astype(np.float64)
                assert np.all(np.abs(frame.depth_m[name] - written) <= 0.5e-3 + 1e-5 * np.maximum(written, 1))
    np.testing.assert_array_equal(image_a, before_a)  # input not mutated
    np.testing.assert_array_equal(image_b, before_b)
    assert index in (None, 0)


@PROPERTY
@given(frames=st.lists(st.tuples(_valid_depth(SHAPE), _valid_depth((3, 4))), min_size=1, max_size=3))
def test_writer_round_trips_random_valid_depth_within_half_a_unit(frames):
    cameras = (Camera("a", Intrinsics(10.0, 10.0, 3.0, 2.0, SHAPE[1], SHAPE[0])),
               Camera("b", Intrinsics(10.0, 10.0, 1.5, 1.0, 4, 3), depth_scale=0.0005))
    with tempfile.TemporaryDirectory() as tmp:
        with SequenceWriter(Path(tmp) / "seq", 30.0, cameras) as writer:
            for image_a, image_b in frames:
                writer.write_frame({"a": image_a, "b": np.minimum(image_b, 32.0)})
        read = list(SequenceReader(Path(tmp) / "seq", strict=True))
    assert [f.index for f in read] == list(range(len(frames)))
    for frame, (image_a, image_b) in zip(read, frames):
        np.testing.assert_allclose(frame.depth_m["a"], image_a.astype(np.float64), rtol=0, atol=0.5e-3 + 1e-5)
        np.testing.assert_allclose(frame.depth_m["b"], np.minimum(image_b, 32.0).astype(np.float64), rtol=0,
                                   atol=0.25e-3 + 1e-5)


# ----------------------------------------------------------------------------------- CSV files
_CSV_CELLS = st.one_of(
    st.integers(-3, 5).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(list(JOINT_NAMES) + ["nose", "", " head ", "1e999", "nan", "-0", "1_0", "0x1", '"', "\x00", "\r"]),
    st.text(max_size=4),
)


@st.composite
def _csv_texts(draw, header):
    """CSV-like text: maybe the right header, then rows of random cells; or just random text."""
    if draw(st.booleans()):
        pieces = st.sampled_from(list("0123456789.,-e\n\r\"' ") + ["nan", "head", "\x00"])
        return "".join(draw(st.lists(pieces, max_size=60)))
    lines = [header if draw(st.booleans()) else ",".join(draw(st.lists(_CSV_CELLS, max_size=8)))]
    n_columns = header.count(",") + 1
    for _ in range(draw(st.integers(0, 6))):
        width = draw(st.sampled_from([n_columns, n_columns, n_columns - 1, n_columns + 1, 0]))
        lines.append(",".join(draw(st.lists(_CSV_CELLS, min_size=width, max_size=width))))
    return draw(st.sampled_from(["\n", "\r\n"])).join(lines) + draw(st.sampled_from(["", "\n"]))


_SEQUENCE_TOML = tomli_w.dumps(_valid_doc() | {"frame_count": 3})


@PROPERTY
@given(text=st.one_of(_csv_texts("frame,timestamp_s"), st.binary(max_size=60)))
def test_random_csv_as_timestamps_gives_increasing_times_or_sequence_format_error(text):
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "sequence.toml").write_text(_SEQUENCE_TOML, encoding="utf-8")
        path = Path(tmp) / "timestamps.csv"
        path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
        try:
            reader = SequenceReader(tmp)
        except SequenceFormatError as exc:
            assert "timestamps.csv" in str(exc)
            return
    assert reader.timestamps_s.shape == (3,)
    assert np.all(np.isfinite(reader.timestamps_s)) and np.all(np.diff(reader.timestamps_s) > 0)


@PROPERTY
@given(text=st.one_of(_csv_texts("frame,person,joint,x,y,z,visible"), st.binary(max_size=60)),
       frame_count=st.integers(0, 4))
def test_random_csv_as_groundtruth_gives_groundtruth_or_sequence_format_error(text, frame_count):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "joints.csv"
        path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
        try:
            gt = read_groundtruth(path, frame_count)
        except SequenceFormatError as exc:
            assert "joints.csv" in str(exc)
            return
    assert isinstance(gt, GroundTruth)
    assert gt.positions_m.shape == (frame_count, len(gt.person_ids), N_JOINTS, 3)
    assert list(gt.person_ids) == sorted(set(gt.person_ids))
    present = ~np.isnan(gt.positions_m).any(axis=-1)
    assert np.isfinite(gt.positions_m[present]).all()
    assert not (gt.visible & ~present).any()  # only present joints can be visible


@PROPERTY
@given(frame_count=st.integers(1, 4), n_persons=st.integers(0, 3), seed=st.integers(0, 2**32 - 1))
def test_groundtruth_round_trip_on_random_data(frame_count, n_persons, seed):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-5, 5, size=(frame_count, n_persons, N_JOINTS, 3))
    positions[rng.random(positions.shape[:3]) < 0.4] = np.nan
    visible = (rng.random(positions.shape[:3]) < 0.5) & ~np.isnan(positions[..., 0])
    person_ids = tuple(sorted(rng.choice(1000, size=n_persons, replace=False).tolist()))
    # persons never present in any frame are not in the file, so they cannot come back
    assume(all((~np.isnan(positions[:, p, :, 0])).any() for p in range(n_persons)))
    with tempfile.TemporaryDirectory() as tmp:
        with SequenceWriter(Path(tmp) / "seq", 30.0, (Camera("a", Intrinsics(10.0, 10.0, 1.5, 1.0, 4, 3)),)) as writer:
            for _ in range(frame_count):
                writer.write_frame(np.zeros((3, 4)))
            writer.write_groundtruth(GroundTruth(person_ids, positions, visible))
        read = SequenceReader(Path(tmp) / "seq").groundtruth()
    assert read.person_ids == person_ids
    np.testing.assert_allclose(read.positions_m, positions, rtol=0, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(read.visible, visible)
