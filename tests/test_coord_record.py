"""Coordination record: byte layout, every decode error, and the receiver's neighbour table."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from comms.coordination import (
    AUX_MAX,
    RECORD_SIZE,
    Admission,
    CoordRecord,
    NeighbourTable,
    RecordError,
    crc16,
    decode,
    encode,
    next_seq,
    quantize,
    seq_newer,
)


def _crc_bitwise(data: bytes) -> int:
    """Reference CRC-16/CCITT-FALSE, bit by bit (independent of binascii)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack("<H", _crc_bitwise(body))


# ------------------------------------------------------------------ layout


def test_crc_check_value():
    # the catalogued check value of CRC-16/CCITT-FALSE
    assert crc16(b"123456789") == 0x29B1 == _crc_bitwise(b"123456789")


def test_byte_layout_hand_computed():
    rec = CoordRecord(sender=7, seq=0x0102, t_ms=123456, value=1.5, aux=0.25)
    # version 1 | sender 7 | seq 0x0102 LE | t_ms 123456 = 0x0001E240 LE
    # | 1.5 float32 = 0x3FC00000 LE | 0.25 float16 = 0x3400 LE | CRC LE
    body = bytes([0x01, 0x07, 0x02, 0x01, 0x40, 0xE2, 0x01, 0x00,
                  0x00, 0x00, 0xC0, 0x3F, 0x00, 0x34])
    assert _crc_bitwise(body) == 0x5E7E
    expected = body + bytes([0x7E, 0x5E])
    data = encode(rec)
    assert data == expected
    assert len(data) == RECORD_SIZE == 16
    assert decode(expected) == rec


def test_layout_negative_and_extreme_fields():
    rec = CoordRecord(sender=250, seq=65535, t_ms=2**32 - 1, value=-2.0, aux=-AUX_MAX)
    data = encode(rec)
    assert data[:14] == bytes([0x01, 0xFA, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF,
                               0x00, 0x00, 0x00, 0xC0, 0xFF, 0xFB])
    assert decode(data) == rec


def test_fits_micromodem_frame():
    # 16 bytes = 128 bits: 1.6 s at 80 bit/s, half of a 32-byte FSK frame
    assert RECORD_SIZE <= 32 and RECORD_SIZE * 8 / 80.0 == 1.6


def test_roundtrip_precision_float32_float16():
    rng = np.random.default_rng(4)
    for v in rng.uniform(-1e4, 1e4, 200):
        q = quantize(CoordRecord(3, 1, 10, float(v), 1.2345))
        assert q.value == float(np.float32(v))
        assert abs(q.value - v) <= 4.9e-4  # half an ulp below 1.6e4 (module docstring)
        assert abs(q.aux - 1.2345) <= 1.2345 * 2**-11


def test_at_rounds_seconds_to_ms_and_wraps_seq():
    r = CoordRecord.at(5, 65536 + 3, 12.3456, 2.0)
    assert r.t_ms == 12346 and r.seq == 3 and r.t_s == pytest.approx(12.346)


# ------------------------------------------------------------------ decode errors


def _good() -> bytes:
    return encode(CoordRecord(9, 42, 5000, 3.25, 0.5))


@pytest.mark.parametrize("n", [0, 1, 15, 17, 32])
def test_decode_wrong_length(n):
    data = (_good() * 3)[:n]
    with pytest.raises(RecordError, match=rf"record is {n} bytes: expected exactly 16"):
        decode(data)


def test_decode_unknown_version():
    data = _with_crc(bytes([2]) + _good()[1:14])
    with pytest.raises(RecordError, match=r"unknown record version 2: this decoder reads version 1"):
        decode(data)


def test_decode_bad_crc_every_single_bit_flip():
    good = _good()
    for bit in range(8, 128):  # every bit after the version byte
        bad = bytearray(good)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(RecordError, match=r"bad CRC: record carries 0x[0-9a-f]{4}, bytes 0\.\.13 give"):
            decode(bytes(bad))


def test_decode_bad_crc_every_double_bit_flip():
    good = _good()
    ok = 0
    for i in range(8, 128):
        for j in range(i + 1, 128):
            bad = bytearray(good)
            bad[i // 8] ^= 1 << (i % 8)
            bad[j // 8] ^= 1 << (j % 8)
            try:
                decode(bytes(bad))
                ok += 1
            except RecordError:
                pass
    assert ok == 0


@pytest.mark.parametrize("sender", [0, 251, 255])
def test_decode_bad_sender(sender):
    body = bytearray(_good()[:14])
    body[1] = sender
    with pytest.raises(RecordError, match=rf"bad sender id {sender}: expected 1\.\.250"):
        decode(_with_crc(bytes(body)))


@pytest.mark.parametrize("field,fmt,offset", [("value", "<f", 8), ("aux", "<e", 12)])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_decode_non_finite(field, fmt, offset, bad):
    body = bytearray(_good()[:14])
    struct.pack_into(fmt, body, offset, bad)
    with pytest.raises(RecordError, match=rf"non-finite {field} .* from sender 9"):
        decode(_with_crc(bytes(body)))


def test_decode_accepts_memoryview_and_bytearray():
    g = _good()
    assert decode(memoryview(g)) == decode(bytearray(g)) == decode(g)


def test_random_garbage_never_decodes_as_valid():
    rng = np.random.default_rng(11)
    ok = 0
    for _ in range(3000):
        data = bytes(rng.integers(0, 256, 16, dtype=np.uint8))
        try:
            decode(data)
            ok += 1
        except RecordError:
            pass
    assert ok == 0


# ------------------------------------------------------------------ record validation


@pytest.mark.parametrize("kw,msg", [
    (dict(sender=0), r"sender = 0: expected an integer in 1\.\.250"),
    (dict(sender=251), r"sender = 251"),
    (dict(sender=True), r"sender = True"),
    (dict(seq=-1), r"seq = -1: expected an integer in 0\.\.65535"),
    (dict(seq=65536), r"seq = 65536"),
    (dict(t_ms=-5), r"t_ms = -5: expected an integer in 0\.\.4294967295"),
    (dict(t_ms=1.0), r"t_ms = 1\.0"),
    (dict(value=math.nan), r"value = nan: expected a finite number"),
    (dict(aux=math.inf), r"aux = inf: expected a finite number"),
    (dict(aux=70000.0), r"aux = 70000\.0: expected \|aux\| <= 65504\.0 \(float16"),
])
def test_record_validation(kw, msg):
    args = dict(sender=1, seq=0, t_ms=0, value=0.0, aux=0.0) | kw
    with pytest.raises(RecordError, match=msg):
        CoordRecord(**args)


def test_encode_value_beyond_float32():
    with pytest.raises(RecordError, match=r"cannot encode .*float too large"):
        encode(CoordRecord(1, 0, 0, 1e39))


def test_record_error_is_value_error():
    assert issubclass(RecordError, ValueError)


# ------------------------------------------------------------------ sequence numbers


def test_seq_newer_wraps():
    assert seq_newer(1, 0) and not seq_newer(0, 1) and not seq_newer(5, 5)
    assert seq_newer(0, 65535) and seq_newer(10, 65530)
    assert not seq_newer(65530, 10)
    assert seq_newer(32767, 0) and not seq_newer(32768, 0)
    assert next_seq(65535) == 0 and next_seq(7) == 8


# ------------------------------------------------------------------ neighbour table


def _rec(sender, seq, t_s, value, aux=0.0):
    return CoordRecord.at(sender, seq, t_s, value, aux)


def test_table_accepts_in_order_and_counts_gaps():
    tab = NeighbourTable(1, neighbours=[2, 3])
    assert tab.update(_rec(2, 0, 0.0, 10.0), t_recv=0.5) is Admission.ACCEPTED
    assert tab.update(_rec(2, 3, 6.0, 16.0), t_recv=7.0) is Admission.ACCEPTED
    e = tab.entry(2)
    assert (e.value, e.seq, e.t_s, e.t_heard, e.accepted, e.missed) == (16.0, 3, 6.0, 7.0, 2, 2)
    assert tab.ids() == [2] and 2 in tab and 3 not in tab and len(tab) == 1


def test_table_drops_reordered_duplicate_stale_own_unknown():
    tab = NeighbourTable(1, neighbours=[2, 3], max_age_s=5.0)
    assert tab.update(_rec(2, 10, 20.0, 5.0), t_recv=21.0) is Admission.ACCEPTED
    # overtaken: older seq (and older time) arrives later
    assert tab.update(_rec(2, 9, 18.0, 4.0), t_recv=21.5) is Admission.REORDERED
    assert tab.update(_rec(2, 10, 20.0, 5.0), t_recv=21.6) is Admission.DUPLICATE
    # newer seq but not newer time: inconsistent sender clock
    assert tab.update(_rec(2, 11, 20.0, 6.0), t_recv=22.0) is Admission.STALE
    # too old on arrival (age 6 s > 5 s)
    assert tab.update(_rec(2, 12, 21.0, 7.0), t_recv=27.0) is Admission.STALE
    assert tab.update(_rec(1, 0, 21.0, 7.0), t_recv=22.0) is Admission.OWN
    assert tab.update(_rec(4, 0, 21.0, 7.0), t_recv=22.0) is Admission.UNKNOWN_SENDER
    # nothing dropped was applied
    assert tab.entry(2).value == 5.0 and tab.entry(2).seq == 10
    c = tab.counts
    assert c == {Admission.ACCEPTED: 1, Admission.REORDERED: 1, Admission.DUPLICATE: 1,
                 Admission.STALE: 2, Admission.OWN: 1, Admission.UNKNOWN_SENDER: 1,
                 Admission.FUTURE: 0, Admission.SEQ_JUMP: 0, Admission.VALUE_JUMP: 0}
    assert tab.dropped == 6


def test_table_seq_wrap_is_in_order():
    tab = NeighbourTable(1)
    assert tab.update(_rec(2, 65535, 1.0, 1.0)) is Admission.ACCEPTED
    assert tab.update(_rec(2, 0, 2.0, 2.0)) is Admission.ACCEPTED
    assert tab.update(_rec(2, 65535, 1.0, 1.0)) is Admission.REORDERED
    assert tab.entry(2).missed == 0


def test_table_predict_and_silence():
    tab = NeighbourTable(5)
    assert tab.silent_for(3.0) == math.inf
    tab.update(_rec(2, 0, 10.0, 100.0), t_recv=11.0)
    tab.update(_rec(3, 0, 12.0, 90.0), t_recv=12.5)
    p = tab.predict(14.0, rate=2.0)
    assert p == {2: pytest.approx(108.0), 3: pytest.approx(94.0)}
    p = tab.predict(14.0, rate={2: 1.0, 3: 0.5})
    assert p == {2: pytest.approx(104.0), 3: pytest.approx(91.0)}
    assert tab.predict(14.0, 2.0, max_age_s=3.0) == {3: pytest.approx(94.0)}
    assert tab.predict_one(3, 13.0, 2.0) == pytest.approx(92.0)
    with pytest.raises(KeyError, match="neighbour 4 has not been heard"):
        tab.predict_one(4, 13.0, 2.0)
    assert tab.silent_for(20.0) == pytest.approx(7.5)
    assert tab.silent_for(20.0, 2) == pytest.approx(9.0)
    assert tab.silent_for(20.0, 9) == math.inf
    tab.forget(3)
    assert tab.silent_for(20.0) == pytest.approx(9.0) and 3 not in tab


def test_table_prediction_tracks_a_ramp_through_loss_and_delay():
    """A neighbour moving at the reference rate is predicted exactly (to float32) from
    delayed, thinned, reordered messages."""
    rng = np.random.default_rng(2)
    tab = NeighbourTable(1, neighbours=[2])
    rate = 1.7
    msgs = []
    for k in range(200):
        t = 2.0 * k
        if rng.random() < 0.3:
            continue
        msgs.append((t + 1.0 + 3.0 * rng.random(), _rec(2, k, t, 50.0 + rate * t)))
    msgs.sort(key=lambda m: m[0])
    worst = 0.0
    for t_recv, rec in msgs:
        tab.update(rec, t_recv)
        worst = max(worst, abs(tab.predict(t_recv, rate)[2] - (50.0 + rate * t_recv)))
    assert worst < 1e-3
    c = tab.counts
    assert c[Admission.REORDERED] > 0
    assert c[Admission.ACCEPTED] + c[Admission.REORDERED] == len(msgs)


@pytest.mark.parametrize("kw,msg", [
    (dict(own_id=0), r"own_id: 0: expected an integer in 1\.\.250"),
    (dict(own_id=1, neighbours=[1, 2]), r"must not contain own_id 1"),
    (dict(own_id=1, neighbours=[300]), r"neighbours: 300"),
    (dict(own_id=1, max_age_s=0.0), r"max_age_s = 0\.0: expected a positive time"),
])
def test_table_bad_arguments(kw, msg):
    with pytest.raises(ValueError, match=msg):
        NeighbourTable(**kw)
