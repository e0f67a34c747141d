"""Fuzzed bags: a small bag written here, damaged in many ways (hypothesis, derandomized, fixed
number of examples), each processed under a time bound. The outcome is always either a
BagError naming the bag, or a dataset every row of which passes the integrity check (values in
range, pixels equal to the strict decode of a frame of the damaged bag that passes its check);
never another exception, never a hang.

``GVFRL_FUZZ_EXAMPLES`` (default 50 per bag kind) sizes the campaign; ``pytest -s`` prints the
tally (cases, named errors, clean datasets) that the README's reliability section quotes.
"""

import os
import signal
import struct
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gvfrl.bags.build import build_dataset
from gvfrl.bags.config import BagTopicsConfig, ImageConfig, StreamConfig
from gvfrl.bags.errors import BagError
from gvfrl.bags.labels import save_waypoints
from gvfrl.bags.mcap import mcap_files
from gvfrl.bags.pipeline import decode_frame
from gvfrl.bags.reader import iter_frames
from gvfrl.bags.synthetic import circle_waypoints, synthetic_process_config, write_synthetic_bag
from gvfrl.data.dataset import open_dataset

pytestmark = pytest.mark.slow

EXAMPLES = int(os.environ.get("GVFRL_FUZZ_EXAMPLES", "50"))
TIME_BOUND_S = 20.0
IMAGE = ImageConfig(width=128, height=72, crop_w=64, crop_h=36, top=4, factor=2)
RAW_TOPICS = BagTopicsConfig()
RAW_TOPICS.camera = StreamConfig(topic="/camera/image_raw", msgtype="sensor_msgs/msg/Image")
TALLY = {}
REASONS = {}


# -- record layouts ---------------------------------------------------------------------------------
def ros1_records(buf: bytes, start: int = 13, end: int | None = None, depth: int = 0):
    """(header_start, header_end, payload_start, payload_end, is_chunk) of every ROS1 record,
    the records inside uncompressed chunks included. A record is ``u32 header_len, header,
    u32 data_len, data``; the header holds ``u32 len, name=value`` fields (``op`` among them)."""
    end = len(buf) if end is None else end
    out, pos = [], start
    while pos + 8 <= end:
        (hl,) = struct.unpack_from("<I", buf, pos)
        h0, h1 = pos + 4, pos + 4 + hl
        if h1 + 4 > end:
            break
        (dl,) = struct.unpack_from("<I", buf, h1)
        d0, d1 = h1 + 4, h1 + 4 + dl
        if d1 > end:
            break
        fields, q = {}, h0
        while q + 4 <= h1:
            (fl,) = struct.unpack_from("<I", buf, q)
            name, _, value = buf[q + 4:q + 4 + fl].partition(b"=")
            fields[name] = value
            q += 4 + fl
        chunk = fields.get(b"op") == b"\x05"
        out.append((pos, h1 + 4, d0, d1, chunk))
        if chunk and fields.get(b"compression") == b"none" and depth == 0:
            out += ros1_records(buf, d0, d1, 1)
        pos = d1
    return out


def mcap_records(buf: bytes, start: int = 8, end: int | None = None, depth: int = 0):
    """The same for MCAP (``u8 opcode, u64 length, body``); a chunk's header is its opcode,
    length and fixed fields up to its records, whose records are listed too."""
    end = len(buf) if end is None else end
    out, pos = [], start
    while pos + 9 <= end:
        op = buf[pos]
        (size,) = struct.unpack_from("<Q", buf, pos + 1)
        body = pos + 9
        if body + size > end:
            break
        if op == 0x06 and depth == 0 and size >= 40:
            (clen,) = struct.unpack_from("<I", buf, body + 28)
            rec0 = body + 32 + clen + 8
            out.append((pos, rec0, rec0, body + size, True))
            out += mcap_records(buf, rec0, body + size, 1)
        else:
            out.append((pos, min(body + 22, body + size), min(body + 22, body + size), body + size, False))
        pos = body + size
    return out


# -- mutations ------------------------------------------------------------------------------------
@st.composite
def mutations(draw, buf: bytes, records):
    """A damaged copy of ``buf`` and a description of the damage."""
    chunks = [r for r in records if r[4]]
    kinds = ["truncate", "flip_header", "flip_payload", "zero_header", "duplicate_chunk"]
    if len(chunks) >= 2:
        kinds.append("reorder_chunks")
    kind = draw(st.sampled_from(kinds))
    b = bytearray(buf)
    if kind == "truncate":
        k = draw(st.integers(0, len(buf) - 1))
        return bytes(b[:k]), f"truncate at {k}"
    if kind in ("flip_header", "flip_payload", "zero_header"):
        r = draw(st.sampled_from(records))
        lo, hi = (r[0], r[1]) if kind != "flip_payload" else (r[2], r[3])
        if hi <= lo:
            lo, hi = r[0], r[1]
        if kind == "zero_header":
            b[lo:hi] = bytes(hi - lo)
            return bytes(b), f"zero header {lo}:{hi}"
        at = draw(st.integers(lo, hi - 1))
        n = draw(st.integers(1, 8))
        mask = draw(st.binary(min_size=n, max_size=n).filter(lambda m: any(m)))
        for j, m in enumerate(mask[: len(b) - at]):
            b[at + j] ^= m
        return bytes(b), f"{kind} at {at}, {n} bytes"
    if kind == "duplicate_chunk":
        r = draw(st.sampled_from(chunks))
        return bytes(b[:r[3]] + buf[r[0]:r[3]] + b[r[3]:]), f"duplicate chunk {r[0]}:{r[3]}"
    i, j = sorted(draw(st.lists(st.integers(0, len(chunks) - 1), min_size=2, max_size=2, unique=True)))
    a, c = chunks[i], chunks[j]
    out = buf[:a[0]] + buf[c[0]:c[3]] + buf[a[3]:c[0]] + buf[a[0]:a[3]] + buf[c[3]:]
    return out, f"swap chunks {a[0]} and {c[0]}"


@contextmanager
def time_bound(seconds: float):
    """TimeoutError if the block runs longer than ``seconds`` (SIGALRM; the previous handler and
    timer, e.g. pytest-timeout's, are restored)."""

    def hang(signum, frame):
        raise TimeoutError(f"processing took over {seconds} s (hang?)")

    old = signal.signal(signal.SIGALRM, hang)
    prev_delay, _ = signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        if prev_delay:
            signal.setitimer(signal.ITIMER_REAL, max(prev_delay - seconds, 1.0))


# -- the integrity oracle ------------------------------------------------------------------------------
def assert_rows_pass(ds: Path, bag: Path, cfg) -> None:
    """Every row: finite values in range, and pixels equal to the checked decode of a frame of
    ``bag`` that passes its check."""
    td, meta = open_dataset(ds)
    assert meta["complete"] and td.batch_size[0] == meta["n_rows"] > 0
    for k in ("alpha", "beta", "speed", "action", "last_action", "stamp"):
        assert td[k].isfinite().all(), k
    assert (td["alpha"].abs() <= 1).all() and (td["beta"].abs() <= np.pi / 2 + 1e-6).all()
    assert (td["action"].abs() <= cfg.checks.max_abs_action).all() and (td["speed"] >= 0).all()
    stamp = td["stamp"].numpy()
    assert (np.diff(stamp) > 0).all()
    good = set()
    n_frames = meta["bags"][0]["frames"]
    for _, _, msg in iter_frames(bag, cfg.bags, np.arange(n_frames)):
        try:
            good.add(decode_frame(msg, cfg.bags.camera.msgtype, cfg.image).tobytes())
        except ValueError:
            pass
    pix = td["pixels"][:, 0].numpy()
    missing = [r for r in range(len(pix)) if pix[r].tobytes() not in good]
    assert not missing, f"rows {missing[:5]} hold pixels of no frame that passes the check"


def run_case(tmp: Path, data: bytes, kind: str, skip: bool, note: str) -> str:
    """Process one damaged bag; returns 'error' or 'clean' (anything else fails the test)."""
    case = tmp / f"case{len(list(tmp.glob('case*')))}"
    case.mkdir()
    if kind == "ros1":
        bag = case / "fuzz.bag"
        bag.write_bytes(data)
        topics = BagTopicsConfig()
    else:
        bag = case / "fuzz"
        bag.mkdir()
        for f in (tmp / "orig_mcap").iterdir():
            (bag / f.name).write_bytes(data if f.suffix == ".mcap" else f.read_bytes())
        topics = RAW_TOPICS
    cfg = synthetic_process_config([bag], case / "ds", tmp / "c.csv", image=IMAGE, bags=topics, skip_bad_frames=skip)
    try:
        with time_bound(TIME_BOUND_S):
            build_dataset(cfg, verbose=False)
    except BagError as err:
        assert str(bag) in str(err) and err.bag == str(bag), f"{note}: error does not name the bag: {err}"
        assert not (case / "ds").exists() and not list(case.glob("ds.tmp-*")), note
        why = REASONS.setdefault(kind, {})
        key = err.reason.split("(")[0].split(":")[0].split(" at byte")[0][:50].strip()
        why[key] = why.get(key, 0) + 1
        return "error"
    assert_rows_pass(case / "ds", bag, cfg)
    return "clean"


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    save_waypoints(tmp / "c.csv", circle_waypoints())
    write_synthetic_bag(tmp / "orig.bag", seconds=3.0, image=IMAGE, chunk_bytes=30_000, jpeg_quality=90)
    write_synthetic_bag(tmp / "orig_mcap", fmt="ros2_mcap", seconds=8.0, image=IMAGE, topics=RAW_TOPICS,
                        raw_images=True)
    return tmp


def _fuzz(kind: str, tmp: Path):
    buf = (tmp / "orig.bag").read_bytes() if kind == "ros1" else mcap_files(tmp / "orig_mcap")[0].read_bytes()
    records = ros1_records(buf) if kind == "ros1" else mcap_records(buf)
    assert sum(r[4] for r in records) >= 2  # several chunks to duplicate and reorder
    tally = TALLY.setdefault(kind, {"cases": 0, "error": 0, "clean": 0})

    @settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None, print_blob=True,
              suppress_health_check=list(HealthCheck))
    @given(m=mutations(buf, records), skip=st.booleans())
    def case(m, skip):
        data, note = m
        tally["cases"] += 1
        tally[run_case(tmp, data, kind, skip, note)] += 1

    case()
    print(f"\nfuzz {kind}: {tally}")
    if os.environ.get("GVFRL_FUZZ_REASONS"):
        print(sorted(REASONS.get(kind, {}).items(), key=lambda kv: -kv[1]))
    assert tally["error"] > 0 and tally["clean"] > 0  # the campaign reaches both outcomes


@pytest.mark.timeout(600, method="thread")
def test_fuzzed_ros1_bags_fail_with_named_errors_or_give_clean_datasets(originals):
    _fuzz("ros1", originals)


@pytest.mark.timeout(600, method="thread")
def test_fuzzed_mcap_bags_fail_with_named_errors_or_give_clean_datasets(originals):
    _fuzz("mcap", originals)


def test_the_oracle_rejects_an_unchecked_corrupt_frame(originals, tmp_path, monkeypatch):
    """The integrity oracle itself: a dataset built with the unchecked OpenCV decoder from a
    bag with a truncated frame fails it."""
    import cv2

    from gvfrl.bags import images as images_mod
    from gvfrl.bags.synthetic import synthetic_frame
    from gvfrl.bags.writer import BagWriter

    bag = tmp_path / "t.bag"
    T0 = 1_700_000_000_000_000_000
    with BagWriter(bag, "ros1", BagTopicsConfig()) as w:
        for k in range(20):
            t = T0 + k * 100_000_000
            jpg = cv2.imencode(".jpg", synthetic_frame(k, IMAGE))[1].tobytes()
            w.write_jpeg(t, t, jpg if k != 7 else jpg[: len(jpg) // 2] + b"\xff\xd9")
            w.write_pose(t, t, 1.5, 0.01 * k, np.pi / 2)
            w.write_action(t, t, 0.0, 0.3)
    cfg = synthetic_process_config([bag], tmp_path / "ds", originals / "c.csv", image=IMAGE)
    with pytest.raises(BagError, match=r"t\.bag, topic /camera/image_color/compressed, t=0\.700 s: camera frame 7: "
                                       r"corrupt JPEG data"):
        build_dataset(cfg, verbose=False)
    monkeypatch.setattr(images_mod, "decode_checked", lambda data, c: images_mod.decode_fast(bytes(data), c))
    build_dataset(cfg, verbose=False)  # unchecked: the half-grey frame goes in
    monkeypatch.undo()
    with pytest.raises(AssertionError, match="pixels of no frame that passes the check"):
        assert_rows_pass(tmp_path / "ds", bag, cfg)
