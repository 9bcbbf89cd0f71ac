"""The loop <-> telemetry-side channel: framing survives any split of the byte stream."""

from __future__ import annotations

import pickle

from titan_driver.apps.telemetry import link


def test_messages_come_out_whole_however_the_stream_is_split() -> None:
    cycle = link.CYCLE.pack(1.5, 7, *range(6), *range(6), *range(6), *range(6), 1, 2, 3, 4, 5, 6, *range(6),
                            *range(6), 5, 500.0, 2, 0.003, 0.3, True, 7, 8, 9, 10, 11, 12)  # fmt: skip
    stream = (
        link.frame(link.SNAPSHOT, cycle)
        + link.frame_object(link.EVENT, (1.0, "mode", 0.5, {"new": "hold"}))
        + link.frame(link.SNAPSHOT, cycle)
    )
    for step in (1, 3, 17, len(stream)):
        reader = link.Reader()
        got = []
        for i in range(0, len(stream), step):
            got += list(reader.feed(stream[i : i + step]))
        assert [k for k, _ in got] == [link.SNAPSHOT, link.EVENT, link.SNAPSHOT]
        assert link.CYCLE.unpack(got[0][1])[:2] == (1.5, 7)
        assert pickle.loads(got[1][1])[1] == "mode"


def test_a_cycle_message_fits_one_atomic_pipe_write() -> None:
    assert link.HEADER.size + link.CYCLE.size <= link.PIPE_BUF


def _status(size: int) -> dict:
    """A status dictionary of about ``size`` bytes pickled, with the lateness bins that grew the real one."""
    return {"mode": "cartesian", "loop_timing": {"wakeup_lateness_bins": [[i, i * 7 + 1] for i in range(size // 9)]}}


def test_a_report_larger_than_one_atomic_write_goes_in_parts_and_comes_out_whole() -> None:
    status = _status(12_000)
    frames = link.report_frames(status, 5)
    assert len(frames) >= 3 and all(len(f) <= link.PIPE_BUF for f in frames)
    stream = b"".join(frames)
    for step in (1, 1000, len(stream)):
        reader, assembler, got = link.Reader(), link.ReportAssembler(), []
        for i in range(0, len(stream), step):
            for kind, body in reader.feed(stream[i : i + step]):
                result = assembler.feed(kind, body)
                if result is not None:
                    got.append(result)
        assert got == [status] and assembler.incomplete == 0
    assert len(link.report_frames({"mode": "hold"}, 6)) == 1  # a small one is a single R, as before


def test_a_report_missing_a_part_is_dropped_and_counted_and_the_next_one_is_whole() -> None:
    first, second = _status(12_000), _status(9_000)
    broken = link.report_frames(first, 1)
    del broken[1]  # the loop could not write this part: the side was behind
    reader, assembler, got = link.Reader(), link.ReportAssembler(), []
    for kind, body in reader.feed(b"".join(broken + link.report_frames(second, 2))):
        result = assembler.feed(kind, body)
        if result is not None:
            got.append(result)
    assert got == [second] and assembler.incomplete == 1
    # a report cut short before its R, then the next one: the parts of the first are not glued to it
    assembler = link.ReportAssembler()
    got = []
    for kind, body in reader.feed(b"".join(link.report_frames(first, 3)[:-1] + link.report_frames(second, 4))):
        result = assembler.feed(kind, body)
        if result is not None:
            got.append(result)
    assert got == [second] and assembler.incomplete == 1


def test_jr3_readings_are_packed_in_atomic_messages_and_come_out_as_the_report_lists_them() -> None:
    """250 readings (a report's worth at 1 kHz) go in messages of at most PIPE_BUF and come out in order, each
    with its stamp, counter, force (N) and torque (N m) as the ``--report`` lists them."""
    readings = [link.pack_wrench(10.0 + i * 0.001, i, (i, -1.5, 2.25), (0.5, i * 0.1, -3.0)) for i in range(250)]
    frames = link.wrench_frames(readings)
    assert len(frames) > 1 and all(len(f) <= link.PIPE_BUF for f in frames)
    got = []
    for kind, body in link.Reader().feed(b"".join(frames)):
        assert kind == link.WRENCH
        got += link.wrench_readings(body)
    assert [r["counter"] for r in got] == list(range(250))
    assert got[7] == {"stamp": 10.007, "counter": 7, "force": [7.0, -1.5, 2.25], "torque": [0.5, 7 * 0.1, -3.0]}
    assert link.wrench_frames([]) == []
