"""Torch's CPU threads from the cores that other processes leave free, measured while training runs.

torch's intra-op threads (OpenMP) meet at a barrier after every operation; a thread that reaches it first
spins before it sleeps. When another process holds a core, the thread that shares it falls behind at every
barrier while the other spins on the core the neighbour needs: two threads beside one busy neighbour ran a
training many times slower than one thread. Fewer threads than free cores costs nothing of the kind.

So the training loop asks `Threads.tick()` once a batch; about once a second it reads the cores' busy time
(/proc/stat, the cores this process may run on) and this process's own CPU time (os.times), takes the
difference as what other processes use, and runs on the cores left, rounded, between 1 and `most`, once the
same count has been asked for `patience` windows in a row (a burst of a second or two moves nothing). A
quiet machine keeps `most` threads from start to end, so its runs are those of a fixed thread count (the
thread count decides the order of the sums, so a run that changed it has other weights, as one on another
CPU has); where /proc/stat is not there (not Linux), the count stays fixed.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import torch

STAT = Path("/proc/stat")
BUSY = (0, 1, 2, 5, 6, 7)     # user, nice, system, irq, softirq, steal (of /proc/stat's cpuN fields)


def cores() -> list[int]:
    """The cores this process may run on."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))


def cpu_jiffies(which: list[int]) -> tuple[int, int]:
    """(busy, total) clock ticks of the given cores since boot, from /proc/stat."""
    busy = total = 0
    for line in STAT.read_text().splitlines():
        name, *fields = line.split()
        if name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in which:
            ticks = [int(x) for x in fields[:8]]
            busy += sum(ticks[i] for i in BUSY)
            total += sum(ticks)
    return busy, total


def own_seconds() -> float:
    """CPU seconds this process has used, all its threads (spinning ones too)."""
    t = os.times()
    return t.user + t.system


class Threads:
    """The training loop's thread count: `most` (train.threads), lowered while other processes hold cores
    when `adapt` (train.threads_from_load). `on_change(threads, others)` is told of every change, `others`
    being the cores the other processes used over the last window."""

    def __init__(self, most: int, adapt: bool = True, window_s: float = 1.0, patience: int = 3, on_change=None):
        torch.set_num_threads(most)
        self.most = torch.get_num_threads()          # what torch took (a test may hold it at 1)
        self.cores = cores()
        self.adapt = adapt and self.most > 1 and STAT.is_file()
        self.window_s, self.patience, self.on_change = window_s, patience, on_change
        self.asked = (self.most, 0)                  # (the count the last windows asked for, how many in a row)
        self.changes: list[tuple[int, float]] = []   # (threads, others) at every change
        self.mark = self.sample() if self.adapt else None

    def sample(self) -> tuple[float, int, int, float]:
        return (time.monotonic(), *cpu_jiffies(self.cores), own_seconds())

    def tick(self) -> int:
        """The thread count to run the next batch on (set in torch already)."""
        now = torch.get_num_threads()
        if not self.adapt or time.monotonic() - self.mark[0] < self.window_s:
            return now
        then, self.mark = self.mark, self.sample()
        busy, total = self.mark[1] - then[1], self.mark[2] - then[2]
        wall = self.mark[0] - then[0]
        if total <= 0 or wall <= 0:
            return now
        # cores busy over the window, minus what this process used of them: what the others hold
        others = max(0.0, busy / total * len(self.cores) - (self.mark[3] - then[3]) / wall)
        want = max(1, min(self.most, round(len(self.cores) - others)))
        self.asked = (want, self.asked[1] + 1 if self.asked[0] == want else 1)
        if want == now or self.asked[1] < self.patience:
            return now
        torch.set_num_threads(want)
        self.changes.append((want, others))
        if self.on_change is not None:
            self.on_change(want, others)
        return want
