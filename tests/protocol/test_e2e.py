"""E2E protection: the CRC-8 SAE J1850 with its data ID, and the receive gate that never follows a forger."""

from __future__ import annotations

import pytest

from titan_driver.protocol.e2e import E2EProtector, ReceiveGate, Verdict, crc8_j1850


def test_crc8_sae_j1850_check_values() -> None:
    # The catalogued check value of CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) and AUTOSAR's examples.
    assert crc8_j1850(b"123456789") == 0x4B
    assert crc8_j1850(bytes([0x00, 0x00, 0x00, 0x00])) == 0x59
    assert crc8_j1850(bytes([0xF2, 0x01, 0x83])) == 0x37
    assert crc8_j1850(bytes([0xFF, 0xFF, 0xFF, 0xFF])) == 0x74


def test_protector_folds_the_data_id_in_and_skips_the_crc_byte() -> None:
    p = E2EProtector(0x182, 7, 6)
    payload = p.protect(bytes([1, 2, 3, 4, 5, 6, 0]))
    assert payload[6] == crc8_j1850(bytes([0x82, 0x01, 1, 2, 3, 4, 5, 6]))
    assert p.valid(payload)
    assert not E2EProtector(0x183, 7, 6).valid(payload)
    middle = E2EProtector(0x182, 4, 1)  # a CRC byte inside the payload is skipped, not summed
    framed = middle.protect(bytes([9, 0, 8, 7]))
    assert framed[1] == crc8_j1850(bytes([0x82, 0x01, 9, 8, 7]))


def test_every_single_bit_flip_is_detected() -> None:
    p = E2EProtector(0x181, 7, 6)
    payload = p.protect(bytes([0x12, 0x34, 0x56, 0x78, 0x9A, 0x42, 0]))
    for bit in range(56):
        flipped = bytearray(payload)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert not p.valid(flipped), bit


def _armed(counter: int = 10) -> ReceiveGate:
    gate = ReceiveGate(window=3, arm_frames=3, loss_after=1.0)
    for k in range(3):
        gate.offer(counter - 2 + k, bytes([k]), (0.0,), 0.0, lambda *a: True)
    assert gate.armed and gate.last_counter == counter
    return gate


def test_gate_arms_on_three_consecutive_frames_only() -> None:
    gate = ReceiveGate(window=3, arm_frames=3, loss_after=1.0)
    ok = lambda *a: True  # noqa: E731
    assert gate.classify(5, b"a", 0.0) is Verdict.ARMING
    assert not gate.offer(5, b"a", (0.0,), 0.0, ok)
    assert not gate.offer(9, b"x", (0.0,), 0.0, ok)  # a stray frame in between does not break the sequence
    assert not gate.offer(6, b"b", (0.0,), 0.0, ok)
    assert gate.offer(7, b"c", (0.0,), 0.0, ok)
    assert gate.armed and gate.last_counter == 7


def test_gate_arming_needs_consistent_values() -> None:
    gate = ReceiveGate(window=3, arm_frames=3, loss_after=1.0)
    close = lambda prev, new, frames, dt: abs(new[0] - prev[0]) < 0.01  # noqa: E731
    for counter, value in ((1, 0.0), (2, 0.5), (3, 1.0)):
        assert not gate.offer(counter, b"", (value,), 0.0, close)
    assert not gate.armed


@pytest.mark.parametrize(("counter", "payload", "verdict"), [
    (11, b"n", Verdict.NEXT), (13, b"n", Verdict.NEXT), (14, b"n", Verdict.OUT_OF_SEQUENCE),
    (9, b"n", Verdict.OUT_OF_SEQUENCE), (10, bytes([2]), Verdict.REPEAT), (10, b"other", Verdict.CONFLICT),
])  # fmt: skip
def test_gate_classifies_against_the_last_accepted_counter(counter: int, payload: bytes, verdict: Verdict) -> None:
    assert _armed(10).classify(counter, payload, 0.1) is verdict


def test_rejected_frames_never_move_the_gate() -> None:
    gate = _armed(10)
    for forged in range(14, 200):  # a forger walking its own sequence out of the window
        assert gate.classify(forged, b"f", 0.1) is Verdict.OUT_OF_SEQUENCE
        gate.offer(forged, b"f", (0.0,), 0.1, lambda *a: True)
    assert gate.last_counter == 10 and gate.competing  # it is reported as a second sequence ...
    assert gate.classify(11, b"g", 0.1) is Verdict.NEXT  # ... and the genuine next frame is still the next


def test_gate_wraps_and_is_lost_after_silence() -> None:
    gate = _armed(255)
    assert gate.classify(0, b"n", 0.5) is Verdict.NEXT
    gate.commit(0, b"n", (0.0,), 0.5)
    assert gate.classify(1, b"n", 1.6) is Verdict.ARMING  # nothing accepted for more than loss_after
    assert not gate.armed
