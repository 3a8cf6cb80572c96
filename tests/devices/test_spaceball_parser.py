"""Spaceball parser (PROTOCOL.md §3.4/§3.5) and operator-input mapping, without I/O.

* every published vector, chunked as given, split at every byte boundary, byte by
  byte and in seeded random chunkings;
* hand-derived cases for each rule (escapes, split reads, LF/NUL, overlong,
  wrong lengths, flow control, replies, unknown headers, K after '.');
* differential fuzzing against an independent reference decoder written in a
  different style (split on raw CR first, then unescape: equivalent per §10);
* the mapping from counts and key bits to the operator input, and the throttle.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robocrane.devices.spaceball import (
    OperatorInput,
    RateThrottle,
    SpaceballConfig,
    SpaceballMapper,
    SpaceballParser,
    buttons_from_keys,
)
from robocrane.devices.spaceball_protocol import (
    MAX_PACKET_BYTES,
    KeysEvent,
    family_of,
    firmware_version,
    model_from_hm_reply,
    parse_descriptor_line2,
    reset_kind,
)
from robocrane.errors import ConfigError

# --------------------------------------------------------------------------- vectors


def _vectors_path() -> Path:
    here = Path(__file__).resolve()
    candidates = [
        os.environ.get("SPACEBALL_VECTORS", ""),
        *(str(p / "shared" / "spaceball" / "vectors.json") for p in here.parents),
        "/work/shared/spaceball/vectors.json",
    ]
    for c in candidates:
        if c and Path(c).is_file():
            return Path(c)
    raise FileNotFoundError(
        "vectors.json not found: set SPACEBALL_VECTORS or keep shared/ beside the repository"
    )


VECTORS: list[dict[str, Any]] = json.loads(_vectors_path().read_text())["vectors"]
VECTOR_IDS = [v["id"] for v in VECTORS]


def _stream(vector: dict[str, Any]) -> bytes:
    return b"".join(bytes.fromhex(c) for c in vector["chunks_hex"])


def run(chunks: list[bytes], parser: SpaceballParser | None = None) -> list[dict[str, Any]]:
    p = parser or SpaceballParser()
    out: list[dict[str, Any]] = []
    for c in chunks:
        out += [e.as_dict() for e in p.feed(c)]
    return out


def test_vectors_file_is_the_published_one() -> None:
    assert len(VECTORS) == 8
    for v in VECTORS:
        assert _stream(v) == bytes.fromhex(v["stream_hex"])


@pytest.mark.parametrize("vector", VECTORS, ids=VECTOR_IDS)
def test_vector_as_chunked(vector: dict[str, Any]) -> None:
    assert run([bytes.fromhex(c) for c in vector["chunks_hex"]]) == vector["expected_events"]


@pytest.mark.parametrize("vector", VECTORS, ids=VECTOR_IDS)
def test_vector_split_at_every_boundary(vector: dict[str, Any]) -> None:
    data = _stream(vector)
    for i in range(len(data) + 1):
        assert run([data[:i], data[i:]]) == vector["expected_events"], f"split at {i}"


@pytest.mark.parametrize("vector", VECTORS, ids=VECTOR_IDS)
def test_vector_byte_by_byte_and_random_chunks(vector: dict[str, Any]) -> None:
    data = _stream(vector)
    assert run([data[i : i + 1] for i in range(len(data))]) == vector["expected_events"]
    rng = random.Random(vector["id"])
    for _ in range(50):
        cuts = sorted(rng.sample(range(len(data) + 1), rng.randint(0, min(6, len(data)))))
        chunks = [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True)]
        assert run(chunks) == vector["expected_events"]


@pytest.mark.parametrize("vector", VECTORS, ids=VECTOR_IDS)
def test_vector_diagnostics_stay_out_of_events(vector: dict[str, Any]) -> None:
    p = SpaceballParser()
    run([_stream(vector)], p)
    if not vector.get("expected_diagnostics"):
        assert list(p.diagnostics) == []


# --------------------------------------------------------------------------- rule-derived cases


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def motion(period: int, t: tuple[int, int, int], r: tuple[int, int, int]) -> dict[str, Any]:
    return {
        "type": "motion",
        "period_raw": period,
        "period_ms": period / 16,
        "translation": list(t),
        "rotation": list(r),
    }


def keys(raw: str, pressed: list[str], hand: str | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {
        "type": "keys",
        "source": "K" if hand is None else ".",
        "raw": raw,
        "pressed": pressed,
    }
    if hand is not None:
        out["handedness"] = hand
    return out


def reply(header: str, raw: str = "") -> dict[str, Any]:
    return {"type": "reply", "header": header, "raw": raw}


def text(t: str) -> dict[str, Any]:
    return {"type": "text", "header": t[0], "text": t}


XON = {"type": "xon"}
XOFF = {"type": "xoff"}
D_ZERO = b"D" + bytes(14) + b"\r"
BANNER1 = b"@1 Spaceball alive and well after a poweron reset."
BANNER2 = b"@2 Firmware version 2.42 created on 24-Oct-1997."

CASES: list[tuple[str, list[bytes], list[dict[str, Any]]]] = [
    # V04-like: an escape split over two reads
    (
        "split_escape",
        [h("44 00 5E"), h("4D 00 00 00 00 00 00 00 00 00 00 00 00 0D")],
        [motion(13, (0, 0, 0), (0, 0, 0))],
    ),
    (
        "split_escape_then_caret",
        [h("44 5E"), h("5E 5E"), h("5E") + bytes(12) + b"\r"],
        [motion(0x5E5E, (0, 0, 0), (0, 0, 0))],
    ),
    # V05-like: LF and NUL inside a D packet are data
    (
        "lf_nul_inside_d",
        [h("44 00 0A 0A 00 00 0A 00 00 0A 0A 0A 0A 00 00 0D")],
        [motion(10, (2560, 10, 0), (2570, 2570, 0))],
    ),
    ("lf_nul_before_packet_skipped", [h("0A 00 0A 00 4B 40 41 0D 0A")], [keys("4041", ["1"])]),
    ("lf_right_after_header_is_data", [h("4B 0A 40 0D")], [keys("0a40", ["6", "8"])]),
    (
        "crlf_banner",
        [b"\x11\r\n" + BANNER1 + b"\r\n" + BANNER2 + b"\r\n"],
        [XON, text(BANNER1.decode()), text(BANNER2.decode())],
    ),
    ("nuls_and_no_cr_before_banner", [b"\x00\x00\x00" + BANNER1 + b"\r"], [text(BANNER1.decode())]),
    (
        "software_reset_4000",
        [b"@1 Spaceball is alive and well after a software reset.\r"],
        [text("@1 Spaceball is alive and well after a software reset.")],
    ),
    # V20-like: CR ends a packet even right after '^'; the '^' is discarded
    ("caret_then_cr_ends_packet", [h("4B 40 41 5E 0D")], [keys("4041", ["1"])]),
    (
        "caret_then_cr_short_d_dropped",
        [b"D" + bytes(13) + b"^\r" + D_ZERO],
        [motion(0, (0, 0, 0), (0, 0, 0))],
    ),
    ("lone_caret_cr", [b"^\r^\r\r"], []),
    # bad escapes keep the byte (kernel, libsball, VRPN)
    ("bad_escape_keeps_byte", [h("4B 5E 41 42 0D")], [keys("4142", ["2", "5"])]),
    (
        "lowercase_is_not_an_escape_letter",
        [h("4B 5E 6D 40 0D")],
        [keys("6d40", ["5", "7", "8", "rezero3003"])],
    ),
    ("escaped_lf_at_start_is_stored", [h("5E 0A 0D")], [{"type": "unknown", "raw": "0a"}]),
    ("escaped_header_byte", [h("5E 44") + bytes(14) + b"\r"], [motion(0, (0, 0, 0), (0, 0, 0))]),
    (
        "raw_QMS_are_data",
        [b"K" + h("51 4D") + b"\r", b"KSQ\r"],
        [
            keys("514d", ["1", "3", "4", "5", "pick"]),
            keys("5351", ["1", "5", "6", "left3003", "pick"]),
        ],
    ),
    # V22-like: XON/XOFF anywhere are flow control, reported where they occur
    ("xon_inside_packet", [h("4B 40 11 41 0D")], [XON, keys("4041", ["1"])]),
    (
        "xoff_between_caret_and_letter",
        [h("4B 5E 13 4D 40 0D")],
        [XOFF, keys("0d40", ["5", "7", "8"])],
    ),
    ("flow_split_escape", [h("4B 5E"), h("11"), h("51 40 0D")], [XON, keys("1140", ["5", "pick"])]),
    ("flow_only", [h("11 13 11")], [XON, XOFF, XON]),
    (
        "flow_inside_text",
        [b"@2 Firmware\x13 version\x11 2.42.\r"],
        [XOFF, XON, text("@2 Firmware version 2.42.")],
    ),
    # lengths
    (
        "d_14_and_16_dropped",
        [b"D" + bytes(13) + b"\r", b"D" + bytes(15) + b"\r", D_ZERO],
        [motion(0, (0, 0, 0), (0, 0, 0))],
    ),
    ("k_2_and_4_dropped", [b"K@\r", b"K@@@\r", b"K\r", b"K@@\r"], [keys("4040", [])]),
    ("short_dot_does_not_set_4000", [b".@\r", b".@@@\r", b"K@A\r"], [keys("4041", ["1"])]),
    (
        "k_after_dot_ignored",
        [b".@@\r", b"K@A\r", b".@A\r"],
        [keys("4040", [], "left"), keys("4041", ["1"], "left")],
    ),
    (
        "escaped_bytes_count_once",
        [b"K^^^^\r"],
        [keys("5e5e", ["2", "3", "4", "6", "7", "8", "left3003", "pick"])],
    ),
    # every bit name, in the documented order
    (
        "k_all_bits",
        [b"K\x7f\x7f\r"],
        [
            keys(
                "7f7f",
                [
                    "1",
                    "2",
                    "3",
                    "4",
                    "5",
                    "6",
                    "7",
                    "8",
                    "left3003",
                    "pick",
                    "rezero3003",
                    "right3003",
                ],
            )
        ],
    ),
    (
        "dot_all_bits_right",
        [b".\x7f\xff\r"],
        [keys("7fff", [str(i) for i in range(1, 13)], "right")],
    ),
    ("k_bit7_ignored", [b"K\xc0\x80\r"], [keys("c080", [])]),
    # numbers
    (
        "d_extremes",
        [b"D" + struct.pack(">H6h", 0xFFFF, 32767, -32768, -1, 1, 0, -2) + b"\r"],
        [motion(0xFFFF, (32767, -32768, -1), (1, 0, -2))],
    ),
    # errors
    (
        "error_all_4000_bits",
        [b"E\x7f\x7f\r"],
        [
            {
                "type": "error",
                "raw": "7f7f",
                "text": "\x7f\x7f",
                "sb4000_flags": [
                    "E1_eclipse_register_error",
                    "E2_eeprom_checksum_incorrect",
                    "E3_eclipse_timed_out",
                    "E4_transmit_timeout",
                    "E5_receive_queue_overflow",
                    "E6_receive_error",
                    "E8_packet_too_long",
                    "E9_packet_ignored",
                    "E10_command_unrecognized",
                ],
            }
        ],
    ),
    (
        "error_2003_letters",
        [b"E\r", b"EH\r", b"EDEF\r"],
        [
            {"type": "error", "raw": "", "text": "", "sb4000_flags": []},
            {"type": "error", "raw": "48", "text": "H", "sb4000_flags": []},
            {"type": "error", "raw": "444546", "text": "DEF", "sb4000_flags": []},
        ],
    ),
    (
        "error_escaped_payload",
        [b"E^M@\r"],
        [
            {
                "type": "error",
                "raw": "0d40",
                "text": "\r@",
                "sb4000_flags": ["E8_packet_too_long", "E10_command_unrecognized"],
            }
        ],
    ),
    # replies and text
    (
        "replies",
        [
            b"Z" + bytes(12) + b"\r",
            b"M\r",
            b"MSSV\r",
            b"%hello\r",
            b"?Q\r",
            b"a271032E\r",
            b"CB@\r",
            b"FT?\r",
            b"NT\r",
            b"P@r@r\r",
            b"S\r",
            b"YS\r",
            b"-\r",
            b"A271032\r",
            b"B\r",
        ],
        [
            reply("Z", "00" * 12),
            reply("M"),
            reply("M", "535356"),
            reply("%", b"hello".hex()),
            reply("?", "51"),
            reply("a", b"271032E".hex()),
            reply("C", "4240"),
            reply("F", "543f"),
            reply("N", "54"),
            reply("P", "40724072"),
            reply("S"),
            reply("Y", "53"),
            reply("-"),
            reply("A", b"271032".hex()),
            reply("B"),
        ],
    ),
    (
        "text_lines",
        [b"Hm2003B\r", b'"1 Spaceball 4000 FLX\r', b"@\r", b"HvFirmware version 2.42\r"],
        [
            text("Hm2003B"),
            text('"1 Spaceball 4000 FLX'),
            text("@"),
            text("HvFirmware version 2.42"),
        ],
    ),
    ("text_high_bytes", [b"H\xe9\xff\r"], [text("H\xe9\xff")]),
    # unknown headers: reported, no state change
    (
        "unknown_headers",
        [
            b" x\r",
            b"\tx\r",
            b"z\r",
            b"Q\r",
            b"X12\r",
            b"\x80\x0d",
            b"\x7f\r",
            b"^^A\r",
            b"k\r",
            b"dK\r",
        ],
        [
            {"type": "unknown", "raw": r}
            for r in ("2078", "0978", "7a", "51", "583132", "80", "7f", "5e41", "6b", "644b")
        ],
    ),
    ("empty_packets", [b"\r\r\r\n\r\x00\r"], []),
    ("unterminated_waits", [b"K@", b"A", b"", b"\r"], [keys("4041", ["1"])]),
]


@pytest.mark.parametrize(("chunks", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_rule_case(chunks: list[bytes], expected: list[dict[str, Any]]) -> None:
    assert run(chunks) == expected
    data = b"".join(chunks)
    assert run([data[i : i + 1] for i in range(len(data))]) == expected
    assert run([data]) == expected


def test_length_limit_is_128_decoded_bytes() -> None:
    ok = b"@" + b"a" * (MAX_PACKET_BYTES - 1)
    assert run([ok + b"\r"]) == [text(ok.decode())]
    p = SpaceballParser()
    assert run([ok + b"b\r", D_ZERO], p) == [motion(0, (0, 0, 0), (0, 0, 0))]
    assert p.diagnostics[-1]["type"] == "dropped"
    assert p.diagnostics[-1]["reason"] == "overlong"
    # escapes count as one decoded byte: 255 raw bytes, 128 decoded → accepted
    esc = b"H" + b"^^" * (MAX_PACKET_BYTES - 1)
    assert run([esc + b"\r"]) == [text("H" + "^" * (MAX_PACKET_BYTES - 1))]
    assert run([esc + b"^^\r"]) == []
    # a very long run of garbage is dropped and the next CR recovers
    assert run([b"D" * 10_000 + b"\r" + D_ZERO]) == [motion(0, (0, 0, 0), (0, 0, 0))]


def test_sb4000_flag_and_reset() -> None:
    p = SpaceballParser()
    p.feed(b".@@\r")
    assert p.sb4000
    assert p.feed(b"K@A\r") == []
    assert p.diagnostics[-1]["type"] == "ignored"
    p.reset()
    assert not p.sb4000
    assert [e.as_dict() for e in p.feed(b"K@A\r")] == [keys("4041", ["1"])]


def test_reset_forgets_a_partial_packet() -> None:
    p = SpaceballParser()
    p.feed(b"K@^")
    p.reset()
    assert [e.as_dict() for e in p.feed(b"K@A\r")] == [keys("4041", ["1"])]


def test_diagnostics_are_bounded() -> None:
    p = SpaceballParser()
    p.feed(b"D\r" * 1000)
    assert p.diagnostic_count == 1000
    assert len(p.diagnostics) <= 256


def test_feed_accepts_bytearray_and_memoryview() -> None:
    data = _stream(VECTORS[0])
    assert run([bytearray(data)]) == run([data]) == run([memoryview(data)])


# --------------------------------------------------------------------------- reference decoder

_REPLY = set("CFMNPZSY-AaB%?")


def reference_decode(stream: bytes) -> list[dict[str, Any]]:
    """Independent reading of §3.4/§3.5: split on raw CR, then unescape each frame."""
    events: list[dict[str, Any]] = []
    frame: list[int] = []
    sb4000 = False
    for b in stream:
        if b == 0x11 or b == 0x13:
            events.append({"type": "xon" if b == 0x11 else "xoff"})
        elif b != 0x0D:
            frame.append(b)
        else:
            decoded: list[int] = []
            i = 0
            while i < len(frame):
                if frame[i] == 0x5E:
                    if i + 1 < len(frame):
                        nxt = frame[i + 1]
                        decoded.append(nxt & 0x1F if nxt in (0x4D, 0x51, 0x53) else nxt)
                    i += 2
                    continue
                if decoded or frame[i] not in (0x00, 0x0A):
                    decoded.append(frame[i])
                i += 1
            frame = []
            if not decoded or len(decoded) > 128:
                continue
            pkt = bytes(decoded)
            hdr, body = chr(pkt[0]), pkt[1:]
            if hdr == "D":
                if len(pkt) == 15:
                    v = [
                        int.from_bytes(pkt[k : k + 2], "big", signed=True) for k in range(3, 15, 2)
                    ]
                    period = int.from_bytes(pkt[1:3], "big")
                    events.append(motion(period, (v[0], v[1], v[2]), (v[3], v[4], v[5])))
            elif hdr in "K.":
                if len(pkt) != 3 or (hdr == "K" and sb4000):
                    continue
                b0, b1 = body
                if hdr == "K":
                    nums = [n for n in range(1, 9) if (b1 if n <= 4 else b0) >> ((n - 1) % 4) & 1]
                    named = {
                        "left3003": b1 & 16,
                        "pick": b0 & 16,
                        "rezero3003": b0 & 32,
                        "right3003": b1 & 32,
                    }
                    pressed = [str(n) for n in nums] + sorted(k for k, v in named.items() if v)
                    events.append(keys(body.hex(), pressed))
                else:
                    sb4000 = True
                    bits = [
                        b1 & 1,
                        b1 & 2,
                        b1 & 4,
                        b1 & 8,
                        b1 & 16,
                        b1 & 32,
                        b1 & 128,
                        b0 & 1,
                        b0 & 2,
                        b0 & 4,
                        b0 & 8,
                        b0 & 16,
                    ]
                    pressed = [str(i + 1) for i, bit in enumerate(bits) if bit]
                    events.append(keys(body.hex(), pressed, "right" if b0 & 32 else "left"))
            elif hdr == "E":
                flags: list[str] = []
                if len(body) == 2:
                    names1 = [
                        "E1_eclipse_register_error",
                        "E2_eeprom_checksum_incorrect",
                        "E3_eclipse_timed_out",
                        "E4_transmit_timeout",
                        "E5_receive_queue_overflow",
                        "E6_receive_error",
                    ]
                    names0 = ["E8_packet_too_long", "E9_packet_ignored", "E10_command_unrecognized"]
                    flags = [n for k, n in enumerate(names1) if body[1] >> k & 1]
                    flags += [n for k, n in enumerate(names0) if body[0] >> k & 1]
                events.append(
                    {
                        "type": "error",
                        "raw": body.hex(),
                        "text": body.decode("latin-1"),
                        "sb4000_flags": flags,
                    }
                )
            elif hdr in '@H"':
                events.append(text(pkt.decode("latin-1")))
            elif hdr in _REPLY:
                events.append(reply(hdr, body.hex()))
            else:
                events.append({"type": "unknown", "raw": pkt.hex()})
    return events


@pytest.mark.parametrize("vector", VECTORS, ids=VECTOR_IDS)
def test_reference_decoder_agrees_with_vectors(vector: dict[str, Any]) -> None:
    assert reference_decode(_stream(vector)) == vector["expected_events"]


@pytest.mark.parametrize(("chunks", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_reference_decoder_agrees_with_rule_cases(chunks: list[bytes], expected: list[Any]) -> None:
    assert reference_decode(b"".join(chunks)) == expected


# --------------------------------------------------------------------------- fuzzing

INTERESTING = b'\r\r\r\x11\x13^^^\n\x00DK.E@H"?CFMNPZSY-AaB%QMSz @\x7f\x80\xff'
EVENT_KEYS = {
    "motion": {"type", "period_raw", "period_ms", "translation", "rotation"},
    "keys": {"type", "source", "raw", "pressed"},
    "error": {"type", "raw", "text", "sb4000_flags"},
    "text": {"type", "header", "text"},
    "reply": {"type", "header", "raw"},
    "unknown": {"type", "raw"},
    "xon": {"type"},
    "xoff": {"type"},
}


def _check_event(e: dict[str, Any]) -> None:
    kind = e["type"]
    expected_keys = EVENT_KEYS[kind] | ({"handedness"} if e.get("source") == "." else set())
    assert set(e) == expected_keys
    if kind == "motion":
        assert 0 <= e["period_raw"] <= 0xFFFF
        assert all(-32768 <= v <= 32767 for v in e["translation"] + e["rotation"])
    elif kind == "keys":
        assert len(bytes.fromhex(e["raw"])) == 2
    elif kind in ("text", "reply", "unknown", "error"):
        size = len(e.get("text", "")) if kind == "text" else len(bytes.fromhex(e["raw"]))
        assert size <= MAX_PACKET_BYTES


def _random_stream(rng: random.Random) -> bytes:
    parts = []
    for _ in range(rng.randint(1, 12)):
        r = rng.random()
        if r < 0.4:
            parts.append(bytes(rng.choice(INTERESTING) for _ in range(rng.randint(0, 20))))
        elif r < 0.6:
            parts.append(rng.randbytes(rng.randint(0, 40)))
        elif r < 0.8:
            payload = rng.randbytes(14)
            esc = payload.replace(b"^", b"^^").replace(b"\r", b"^M")
            parts.append(b"D" + esc.replace(b"\x11", b"^Q").replace(b"\x13", b"^S") + b"\r")
        else:
            parts.append(rng.choice([b"K", b".", b"E"]) + rng.randbytes(rng.randint(0, 4)) + b"\r")
    return b"".join(parts)


def test_seeded_random_streams_match_reference() -> None:
    rng = random.Random(20240611)
    for _ in range(3000):
        data = _random_stream(rng)
        cuts = sorted(rng.sample(range(len(data) + 1), min(len(data) + 1, rng.randint(0, 5))))
        chunks = [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True)]
        got = run(chunks)
        assert got == reference_decode(data), data.hex(" ")
        for e in got:
            _check_event(e)


streams = st.lists(
    st.one_of(
        st.binary(max_size=40),
        st.lists(st.sampled_from(list(INTERESTING)), max_size=30).map(bytes),
    ),
    max_size=8,
).map(b"".join)


@settings(
    max_examples=300,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(data=streams, cuts=st.lists(st.integers(0, 400), max_size=6))
def test_fuzz_never_raises_is_chunking_invariant_and_matches_reference(
    data: bytes, cuts: list[int]
) -> None:
    points = sorted({c for c in cuts if c <= len(data)})
    chunks = [data[a:b] for a, b in zip([0, *points], [*points, len(data)], strict=True)]
    got = run(chunks)
    assert got == run([data]) == reference_decode(data)
    for e in got:
        _check_event(e)


@settings(max_examples=200, derandomize=True, deadline=None, database=None)
@given(garbage=st.binary(max_size=300))
def test_fuzz_recovers_on_next_cr(garbage: bytes) -> None:
    p = SpaceballParser()
    p.feed(garbage)
    good = b"D" + struct.pack(">H6h", 800, 1, -2, 3, -4, 5, -6) + b"\r"
    events = [e.as_dict() for e in p.feed(b"\r" + good)]
    assert events[-1] == motion(800, (1, -2, 3), (-4, 5, -6))
    assert all(
        e["type"] in ("xon", "xoff", "unknown", "text", "reply", "error", "keys", "motion")
        for e in events
    )


# --------------------------------------------------------------------------- identification


def test_identification_helpers() -> None:
    assert reset_kind(BANNER1.decode()) == "poweron"
    assert reset_kind("@1 Spaceball is alive and well after a software reset.") == "software"
    assert reset_kind("@1 garbled") == "unknown"
    assert reset_kind(BANNER2.decode()) is None
    assert firmware_version(BANNER2.decode()) == "2.42"
    assert firmware_version("HvFirmware version 2.42 created on 24-Oct-1997") == "2.42"
    assert firmware_version("@1 Spaceball") is None
    assert [model_from_hm_reply(t) for t in ("Hm2003B", "Hm2003C", "Hm3003C", "HvFirmware v")] == [
        "2003B",
        "2003C",
        "3003C",
        "4000FLX",
    ]
    assert model_from_hm_reply("Hm9999") is None
    assert [family_of(m) for m in ("2003B", "3003C", "4000FLX", "1003", None, "x")] == [
        "2003",
        "3003",
        "4000FLX",
        "2003",
        None,
        None,
    ]
    line2 = '"2 B:12 L PnP:0 Az:0 Sns:S 2710 32'
    assert len(line2) - 1 == 33
    assert parse_descriptor_line2(line2) == (12, "left")
    assert parse_descriptor_line2('"2 B:12 R PnP:1 Az:1 Sns:C 2710 32') == (12, "right")
    assert parse_descriptor_line2('"3 V2.42') == (None, None)


# --------------------------------------------------------------------------- button mapping


def _k(b0: int, b1: int, source: str = "K") -> KeysEvent:
    ev = SpaceballParser().feed(bytes((ord(source), b0, b1, 13)))[0]
    assert isinstance(ev, KeysEvent)
    return ev


def test_buttons_2003_numbers_1_to_9() -> None:
    assert buttons_from_keys(_k(0x51, 0x41), "2003") == {1, 5, 9}  # V06: 1, 5, pick
    assert buttons_from_keys(_k(0x4F, 0x4F), "2003") == set(range(1, 9))
    assert buttons_from_keys(_k(0x48, 0x40), None) == {8}  # unknown model reads as a 2003
    assert buttons_from_keys(_k(0x60, 0x70), "2003") == set()  # 3003-only bits


def test_buttons_3003_left_right_rezero_ignore_pick() -> None:
    assert buttons_from_keys(_k(0x50, 0x60), "3003") == {2}  # right sets pick too
    assert buttons_from_keys(_k(0x40, 0x50), "3003") == {1}
    assert buttons_from_keys(_k(0x60, 0x40), "3003") == {8}


def test_buttons_4000() -> None:
    assert buttons_from_keys(_k(0x57, 0x4F), "4000FLX") == set(range(1, 9))  # K: bit4 = 8
    assert buttons_from_keys(_k(0x48, 0x40), "4000FLX") == set()  # bit3 is always 0
    assert buttons_from_keys(_k(0x71, 0xC1, "."), None) == {1, 7, 8, 12}  # V10
    assert buttons_from_keys(_k(0x7F, 0xFF, "."), "2003") == set(range(1, 13))


# --------------------------------------------------------------------------- axis mapping

IDENTITY = {"permutation": (0, 1, 2, 3, 4, 5), "signs": (1.0,) * 6}


def test_dead_zone_and_rescaling() -> None:
    m = SpaceballMapper(SpaceballConfig(dead_zone=0.1, **IDENTITY))
    fs = np.array([8000, 8000, 8000, 1600, 1600, 1600])
    np.testing.assert_array_equal(m.map((799, -799, 0, 159, -159, 0)), np.zeros(6))
    out = m.map((8000, -8000, 4400, 1600, -880, 161))
    expected = np.array([1.0, -1.0, (0.55 - 0.1) / 0.9, 1.0, -(0.55 - 0.1) / 0.9, 0.0])
    expected[5] = (161 / 1600 - 0.1) / 0.9
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    # continuity at the dead-zone edge and monotonic beyond it
    ramp = [m.map((c, 0, 0, 0, 0, 0))[0] for c in range(0, 8001, 50)]
    assert ramp[0] == 0.0 and abs(ramp[-1] - 1.0) < 1e-12
    assert all(b >= a for a, b in itertools.pairwise(ramp))
    assert m.map(fs * 0.1 + 1)[0] < 1e-3


def test_per_axis_dead_zone_and_full_scale() -> None:
    cfg = SpaceballConfig(
        dead_zone=(0.0, 0.5, 0, 0, 0, 0), full_scale_counts=(100,) * 6, **IDENTITY
    )
    out = SpaceballMapper(cfg).map((10, 40, 0, 0, 0, -50))
    np.testing.assert_allclose(out, [0.1, 0.0, 0, 0, 0, -0.5])


def test_saturation_and_scales() -> None:
    m = SpaceballMapper(SpaceballConfig(dead_zone=0.0, scales=(2, 1, 1, 1, 1, 0.5), **IDENTITY))
    out = m.map((32767, -32768, 4000, 1600, 0, 1600))
    np.testing.assert_allclose(out, [1.0, -1.0, 0.5, 1.0, 0.0, 0.5])
    assert np.all(np.abs(out) <= 1.0)
    assert not out.flags.writeable


def test_default_map_is_a_proper_rotation_with_z_down() -> None:
    cfg = SpaceballConfig(dead_zone=0.0)
    r = cfg.device_to_crane()
    assert np.allclose(r @ r.T, np.eye(6)) and np.isclose(np.linalg.det(r[:3, :3]), 1.0)
    out = SpaceballMapper(cfg).map((0, -4000, 0, 0, 0, 0))  # push the ball down
    np.testing.assert_allclose(out, [0, 0, 0.5, 0, 0, 0])  # platform goes down (+Z)
    out = SpaceballMapper(cfg).map((0, 0, 8000, 0, 1600, 0))  # toward the user, twist about Y
    np.testing.assert_allclose(out, [0, 1, 0, 0, 0, -1])


def test_signs_permutation_and_matrix() -> None:
    cfg = SpaceballConfig(dead_zone=0.0, permutation=(5, 4, 3, 2, 1, 0), signs=(-1, 1, 1, 1, 1, -1))
    out = SpaceballMapper(cfg).map((8000, 0, 0, 0, 0, 1600))
    np.testing.assert_allclose(out, [-1, 0, 0, 0, 0, -1])
    mix = np.zeros((6, 6))
    mix[0, 0] = mix[0, 1] = 0.75
    cfg = SpaceballConfig(dead_zone=0.0, matrix=tuple(map(tuple, mix)))
    np.testing.assert_allclose(
        SpaceballMapper(cfg).map((8000, 8000, 0, 0, 0, 0)), [1, 0, 0, 0, 0, 0]
    )
    np.testing.assert_allclose(
        SpaceballMapper(cfg).map((4000, 0, 0, 0, 0, 0)), [0.375, 0, 0, 0, 0, 0]
    )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dead_zone": 1.0}, "dead_zone"),
        ({"dead_zone": -0.1}, "dead_zone"),
        ({"dead_zone": (0.1, 0.1)}, "dead_zone"),
        ({"full_scale_counts": (0,) * 6}, "full_scale_counts"),
        ({"scales": (-1,) * 6}, "scales"),
        ({"scales": (float("nan"),) * 6}, "scales"),
        ({"permutation": (0, 0, 1, 2, 3, 4)}, "permutation"),
        ({"signs": (1, 1, 1, 1, 1, 0.5)}, "signs"),
        ({"matrix": ((1.0,) * 5,) * 6}, "matrix"),
        ({"timeout_s": 0}, "timeout_s"),
        ({"rate_step": 0}, "rate_step"),
        ({"rate_max": -1}, "rate_max"),
        ({"rate_initial": 2.0}, "rate_initial"),
        ({"model": "5000"}, "model"),
    ],
)
def test_config_validation_names_the_field(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        SpaceballConfig(**kwargs)
    assert info.value.field == field


def test_operator_input_is_frozen() -> None:
    inp = OperatorInput(1.0, np.zeros(6), frozenset({1}), False)
    with pytest.raises(AttributeError):
        inp.stale = True  # type: ignore[misc]
    assert not inp.axes.flags.writeable


# --------------------------------------------------------------------------- throttle


def test_throttle_edges_and_bounds() -> None:
    t = RateThrottle(step=0.25, rate_max=0.6)
    assert t.update(frozenset({3})) == 0.25
    assert t.update(frozenset({3})) == 0.25  # held: no new edge
    assert t.update(frozenset({3, 5})) == 0.25  # another button does not re-trigger 3
    t.update(frozenset())
    assert t.update(frozenset({3})) == 0.5
    t.update(frozenset())
    assert t.update(frozenset({3})) == 0.6  # capped at rate_max
    t.update(frozenset())
    assert t.update(frozenset({3})) == 0.6
    assert t.update(frozenset({2})) == pytest.approx(0.35)
    t.update(frozenset())
    assert t.update(frozenset({2})) == pytest.approx(0.1)
    t.update(frozenset())
    assert t.update(frozenset({2})) == 0.0  # floored at 0
    t.update(frozenset())
    assert t.update(frozenset({2})) == 0.0
    t.update(frozenset())
    t.update(frozenset({3}))
    assert t.update(frozenset({3, 1})) == 0.0  # button 1 zeroes


def test_throttle_simultaneous_presses_and_rebase() -> None:
    t = RateThrottle(step=0.1, rate_max=1.0, initial=0.5)
    assert t.update(frozenset({1, 3})) == 0.0  # zero wins
    t.rebase(frozenset({3}))
    assert t.update(frozenset({3})) == 0.0  # rebased: 3 was already held
    for _ in range(30):
        t.update(frozenset())
        t.update(frozenset({3}))
    assert t.rate == 1.0
    for _ in range(3):
        t.update(frozenset())
        t.update(frozenset({2}))
    assert t.rate == pytest.approx(0.7)
