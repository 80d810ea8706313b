"""State table: snapshots, ages, exact overwrite counts, concurrent writer and readers, cost."""

import math
import threading

import pytest

from powersteer.devices.statetable import Row, StateTable


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_rows_sequence_and_age():
    clock = FakeClock()
    table = StateTable(4, name="wrist", clock=clock)
    assert table.latest() is None and table.age() == math.inf and len(table) == 0
    assert table.write("a") == 1
    clock.now = 100.25
    assert table.age() == 0.25
    assert table.age(now=101.0) == 1.0
    assert table.write("b", t=200.0) == 2
    assert table.latest() == Row(200.0, 2, "b")
    with pytest.raises(ValueError, match="finite"):
        table.write("c", t=float("nan"))
    with pytest.raises(ValueError, match="positive integer"):
        StateTable(0)


def test_read_since_counts_overwrites_exactly():
    table = StateTable(4)
    for i in range(10):
        table.write(i, t=float(i))
    rows, lost = table.read_since(0)
    assert [r.seq for r in rows] == [7, 8, 9, 10] and lost == 6
    assert [r.value for r in rows] == [6, 7, 8, 9]
    rows, lost = table.read_since(8)
    assert [r.seq for r in rows] == [9, 10] and lost == 0
    assert table.read_since(10) == ([], 0)
    assert table.read_since(99) == ([], 0)
    assert table.get(6) is None and table.get(7).value == 6 and table.get(11) is None
    assert len(table) == 4
    with pytest.raises(ValueError, match="pass 0"):
        table.read_since(-1)


def test_concurrent_writer_and_readers_see_whole_rows_and_exact_losses():
    table = StateTable(8)
    n_writes = 20000
    stop = threading.Event()
    errors: list[str] = []
    results: list[tuple[int, int]] = []

    def writer():
        for k in range(1, n_writes + 1):
            # the value repeats the sequence number the table will assign, in several forms
            table.write((k, -k, float(k) * 0.5), t=float(k))
        stop.set()

    def reader(use_latest: bool):
        last = 0
        seen = lost_total = 0
        while True:
            done = stop.is_set()
            if use_latest:
                row = table.latest()
                if row is not None:
                    k = row.seq
                    if row.value != (k, -k, k * 0.5) or row.t != float(k):
                        errors.append(f"torn latest row {row}")
                    if k < last:
                        errors.append(f"latest went back from {last} to {k}")
                    last = k
            else:
                rows, lost = table.read_since(last)
                if rows:
                    if rows[0].seq != last + 1 + lost:
                        errors.append(f"gap not reported: after {last} got {rows[0].seq} with lost={lost}")
                    for a, b in zip(rows, rows[1:], strict=False):
                        if b.seq != a.seq + 1:
                            errors.append(f"non-contiguous rows {a.seq} -> {b.seq}")
                    for r in rows:
                        if r.value != (r.seq, -r.seq, r.seq * 0.5) or r.t != float(r.seq):
                            errors.append(f"torn row {r}")
                    last = rows[-1].seq
                    seen += len(rows)
                    lost_total += lost
            if done:
                break
        if not use_latest:
            results.append((seen, lost_total))

    threads = [threading.Thread(target=writer)] + [
        threading.Thread(target=reader, args=(flag,)) for flag in (True, False, False)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors, errors[:5]
    assert table.seq == n_writes
    assert len(results) == 2
    for seen, lost in results:
        assert seen + lost == n_writes  # every row was either read or reported lost, exactly once


