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
