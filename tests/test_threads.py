"""core.threads: the training's thread count follows the cores other processes leave free, read from the
cores' busy time less this process's own CPU time (the counters are faked here: no timing is asserted)."""
from __future__ import annotations

import pytest

from pipeline.core import threads as th


class FakeTorch:
    def __init__(self):
        self.n = 0

    def set_num_threads(self, n):
        self.n = n

    def get_num_threads(self):
        return self.n


@pytest.fixture
def machine(monkeypatch):
    """A 2-core machine whose counters the test advances: state["busy"] cores busy in all, state["own"] of
    them this process's, over each 1-second window."""
    state = {"t": 0.0, "busy_j": 0, "total_j": 0, "own_s": 0.0, "busy": 0.0, "own": 0.0}
    torch = FakeTorch()
    monkeypatch.setattr(th, "torch", torch)
    monkeypatch.setattr(th, "cores", lambda: [0, 1])
    monkeypatch.setattr(th, "cpu_jiffies", lambda which: (state["busy_j"], state["total_j"]))
    monkeypatch.setattr(th, "own_seconds", lambda: state["own_s"])
    monkeypatch.setattr(th.time, "monotonic", lambda: state["t"])
    monkeypatch.setattr(th, "STAT", type("Stat", (), {"is_file": lambda self: True})())

    def window(busy: float, own: float):
        state["t"] += 1.0
        state["total_j"] += 200                      # 2 cores x 100 ticks a second
        state["busy_j"] += round(busy * 100)
        state["own_s"] += own
    return torch, window


def test_a_quiet_machine_keeps_every_thread(machine):
    torch, window = machine
    t = th.Threads(2)
    for _ in range(5):
        window(busy=2.0, own=2.0)                    # both cores ours: nobody else
        assert t.tick() == 2
    assert torch.n == 2 and t.changes == []


def test_a_neighbour_takes_a_thread_and_gives_it_back(machine):
    torch, window = machine
    seen = []
    t = th.Threads(2, patience=1, on_change=lambda n, others: seen.append((n, round(others, 2))))
    window(busy=2.0, own=1.3)                        # one busy neighbour beside two spinning threads
    assert t.tick() == 1 and torch.n == 1
    window(busy=2.0, own=1.0)                        # it is still there
    assert t.tick() == 1
    window(busy=1.0, own=1.0)                        # gone: the second core is free again
    assert t.tick() == 2 and torch.n == 2
    assert seen == [(1, 0.7), (2, 0.0)]


def test_a_burst_shorter_than_the_patience_moves_nothing(machine):
    torch, window = machine
    t = th.Threads(2)                                # patience 3 windows
    for _ in range(2):
        window(busy=2.0, own=1.0)                    # two seconds of a neighbour
        assert t.tick() == 2
    window(busy=2.0, own=2.0)                        # gone again: the count never moved
    assert t.tick() == 2 and t.changes == []
    for _ in range(3):
        window(busy=2.0, own=1.0)                    # three in a row: it takes the thread
        t.tick()
    assert torch.n == 1 and t.changes == [(1, 1.0)]


def test_between_windows_and_when_told_not_to_it_does_not_move(machine):
    torch, window = machine
    t = th.Threads(2)
    assert t.tick() == 2                             # no window has passed
    fixed = th.Threads(2, adapt=False)
    window(busy=2.0, own=0.5)
    assert fixed.tick() == 2 and fixed.changes == []


def test_never_below_one_nor_above_the_setting(machine):
    torch, window = machine
    t = th.Threads(2, patience=1)
    window(busy=2.0, own=0.0)                        # two neighbours hold both cores
    assert t.tick() == 1
    window(busy=0.0, own=0.0)
    assert t.tick() == 2                             # not 3 or more: train.threads is the most
