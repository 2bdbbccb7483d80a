"""The fan-out (pipeline/cluster): results in the order given, one task's error not the others', and, on a real
Ray cluster (a head and a worker node, each `ray start` as a process of its own, started once for the tests
here), `layouts` and `simulate --compare` giving the results of `--ray off`, also when a worker node is killed
while it runs a task."""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline import synth
from pipeline.cluster import Done, fan_out, start

RAY_TESTS = pytest.mark.xdist_group("ray")       # `make test` runs these on one xdist worker: one cluster


def square_or_refuse(x: int) -> int:
    if x == 3:
        raise ValueError("three is refused\nsecond line")
    return x * x


def test_in_process_results_keep_their_order_and_an_error_stays_its_own():
    done = fan_out(square_or_refuse, [(1,), (3,), (4,)], ["a", "b", "c"], ray="off", progress=False)
    assert [d.name for d in done] == ["a", "b", "c"]
    assert [d.value for d in done] == [1, None, 16]
    assert done[1].error == "ValueError: three is refused" and done[0].error is None
    assert all(isinstance(d, Done) and d.seconds >= 0 for d in done)


def tiny_layout(root, name: str, seed: int):
    """A tiny synthetic floor with a tiny training (one thread: the same weights in any process)."""
    layout = root / name
    synth.write(layout, synth.PRESETS["tiny"])
    (layout / "layout.yaml").write_text((layout / "layout.yaml").read_text() + (
        f"seed: {seed}\n"
        "scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 1600, test: 200}\n"
        "train: {preset: floor, pretrained: 'off', floor_batch_size: 32, pending_mix: [3, 5], fleet_mix: [2, 4], "
        "floor_epochs: 2, holdout: 100, threads: 1, threads_from_load: false}\n"
        "gate: {eval_states: 500, min_accuracy: {s1: 0.5}}\n"))
    return layout


def rows(stdout: str) -> dict[str, tuple[str, str]]:
    """layout -> (result, accuracy) of the printed table (the time column left out)."""
    out = {}
    for line in stdout.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 4 and cells[0] not in ("layout", "---"):
            out[cells[0]] = (cells[1], cells[3])
    return out


@pytest.mark.slow
@RAY_TESTS
def test_layouts_in_process_and_on_a_cluster_give_the_same_table_and_a_bad_folder_its_own_row(cli, tmp_path, cluster,
                                                                                             onboarded):
    root, _, off = onboarded                                  # `layouts ... --ray off`, run once for the module
    on = cli("--artifacts", tmp_path / "on", "layouts", root / "tiny_a", root / "tiny_b", root / "no_such_layout",
             "--ray", cluster.address)
    assert off.returncode == on.returncode == 1, off.stderr + on.stderr        # the missing folder
    got_off, got_on = rows(off.stdout), rows(on.stdout)
    assert set(got_off) == {"tiny_a", "tiny_b", "no_such_layout"}
    assert got_off == got_on, (off.stdout, on.stdout)                        # bit-identical accuracies
    assert got_off["no_such_layout"][0].startswith("refused: LayoutError") and "not found" in got_off["no_such_layout"][0]
    assert all(re.fullmatch(r"s1 0\.\d{4}", got_off[k][1]) and got_off[k][0] == "promoted" for k in ("tiny_a", "tiny_b"))
    gate = json.loads((tmp_path / "on" / "tiny_b" / "gate.json").read_text())
    assert gate["promoted"] and (tmp_path / "on" / "tiny_b" / "layout.log").read_text().count("[train]") == 1


def test_auto_starts_a_local_ray_with_the_cores_this_process_may_use_and_an_address_joins():
    class FakeRay:
        def __init__(self):
            self.calls = []

        def init(self, **kw):
            self.calls.append(kw)
    ray = FakeRay()
    start(ray, "auto")
    start(ray, "10.0.0.7:6379")
    assert ray.calls[0]["num_cpus"] == len(os.sched_getaffinity(0)) and ray.calls[0]["address"] == "local"
    assert ray.calls[1]["address"] == "10.0.0.7:6379"


# ---------------------------------------------------------------- a real cluster: `ray start` processes

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A Ray head and worker nodes on this machine, each a `ray start --block` in a session of its own, so
    that killing a node's session kills its raylet and its workers and nothing else (`ray stop` would stop
    every Ray on the machine)."""

    def __init__(self, tmp: Path):
        self.tmp, self.port = tmp, free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.nodes: list[subprocess.Popen] = []
        ray = str(Path(sys.executable).with_name("ray"))
        self.ray = ray
        self.node("--head", f"--port={self.port}", "--include-dashboard=false", "--disable-usage-stats")
        try:
            self.wait_for(1)
        except BaseException:
            self.stop()
            raise

    def node(self, *args) -> subprocess.Popen:
        log = open(self.tmp / f"node{len(self.nodes)}.log", "w")
        # Without token authentication, whatever this machine holds: Ray turns it on for a head started where
        # a token is (any local ray.init writes one), and a worker node then joins only in token mode. The
        # drivers (`--ray ADDRESS`) send a token when there is one, which such a cluster takes too.
        # No drain on SIGTERM (Ray 2.60 marks a node draining for up to 30 s first, through the head's GCS,
        # which stop() has stopped beside it: half a minute of teardown for nothing the tests use).
        # The head's health checks every second, a node dead after three failed in a row (Ray's defaults: every 3 s,
        # five, each allowed 10 s): a killed node's tasks go elsewhere within seconds, not in half a minute.
        env = {**os.environ, "RAY_AUTH_MODE": "disabled", "RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S": "0",
               "RAY_health_check_period_ms": "1000", "RAY_health_check_timeout_ms": "3000",
               "RAY_health_check_failure_threshold": "3"}
        p = subprocess.Popen([self.ray, "start", "--block", "--num-cpus=1", *args], stdout=log, env=env,
                             stderr=subprocess.STDOUT, start_new_session=True)
        self.nodes.append(p)
        return p

    def worker(self) -> subprocess.Popen:
        p = self.node(f"--address={self.address}")
        try:
            self.wait_for(sum(n.poll() is None for n in self.nodes))
        except BaseException:
            self.stop()
            raise
        return p

    def alive(self) -> int:
        out = subprocess.run([sys.executable, "-c", "import ray; from pipeline.cluster import start; start(ray, %r); "
                              "print(sum(n['Alive'] for n in ray.nodes()))" % self.address],      # joined as `--ray`
                             capture_output=True, text=True, timeout=120)
        return int(out.stdout.split()[-1]) if out.returncode == 0 and out.stdout.split() else 0

    def started(self) -> int:
        """How many of the running nodes' `ray start` said "Ray runtime started." (a file read, where asking the
        cluster takes a fresh interpreter: seconds)."""
        logs = [self.tmp / f"node{i}.log" for i in range(len(self.nodes))]
        return sum(p.poll() is None and "Ray runtime started" in log.read_text() for p, log in zip(self.nodes, logs))

    def wait_for(self, nodes: int) -> None:
        deadline = time.monotonic() + 120
        while self.started() < nodes and time.monotonic() < deadline:
            time.sleep(0.2)
        while self.alive() < nodes:                               # and then the cluster counts them, as `--ray` joins
            assert time.monotonic() < deadline, f"the Ray cluster at {self.address} did not reach {nodes} nodes: " + \
                "".join(p.read_text() for p in sorted(self.tmp.glob("node*.log")))
            time.sleep(1)

    @staticmethod
    def kill(node: subprocess.Popen) -> None:
        os.killpg(node.pid, signal.SIGKILL)
        node.wait()

    def stop(self) -> None:
        for node in reversed(self.nodes):
            if node.poll() is None:
                os.killpg(node.pid, signal.SIGTERM)       # ray start --block stops its processes on SIGTERM
        for node in self.nodes:
            try:
                node.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.kill(node)
        current = Path("/tmp/ray/ray_current_cluster")         # what `ray start --head` left for ray.init()
        if current.is_file() and current.read_text().strip().endswith(f":{self.port}"):
            current.unlink()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    pytest.importorskip("ray")
    c = Cluster(tmp_path_factory.mktemp("ray"))
    try:
        c.worker()
        yield c
    finally:
        c.stop()


def running_task_in(node: subprocess.Popen) -> bool:
    """Whether a process of `node`'s session is running a task (Ray titles a worker `ray::<function>` while
    it runs one, `ray::IDLE` while it waits)."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            title = (proc / "cmdline").read_bytes().split(b"\0")[0]
            if title.startswith(b"ray::timed") and os.getsid(int(proc.name)) == node.pid:
                return True
        except (OSError, ProcessLookupError):
            continue
    return False


def summaries(sim: Path) -> dict[str, dict]:
    """policy-seed -> summary of a compare's sim folder, the wall seconds left out."""
    out = {}
    for f in sorted(sim.glob("*-seed*.json")):
        summary = json.loads(f.read_text())
        summary.pop("wall_s")
        out[f.stem] = summary
    return out


@pytest.fixture(scope="module")
def onboarded(tmp_path_factory):
    """Two tiny layouts and a missing folder through `layouts --ray off`, in process, once for the module:
    (layouts root, artifacts root, what the command gave). The layouts test compares the cluster's table with
    its table, the compare test starts from its artifacts."""
    import contextlib
    import io

    from conftest import Ran
    from pipeline.__main__ import main
    root = tmp_path_factory.mktemp("onboarded")
    layouts = [tiny_layout(root, name, seed) for name, seed in (("tiny_a", 1), ("tiny_b", 2))]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["--artifacts", str(root / "art"), "layouts", *map(str, layouts), str(root / "no_such_layout"),
                     "--ray", "off"])
    return root, root / "art", Ran(code, out.getvalue(), err.getvalue())


@pytest.mark.slow
@RAY_TESTS
def test_compare_on_a_cluster_gives_the_serial_summaries_also_when_a_worker_node_dies(onboarded, cluster, tmp_path,
                                                                                      cli):
    import shutil
    root, art, _ = onboarded
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    shutil.copytree(art, ref)
    shutil.copytree(art, killed)
    compare = ["simulate", "--compare", "--seeds", "2", "--hours", "2"]     # 4 policies x 2 seeds = 8 shifts
    for name in ("tiny_a", "tiny_b"):                       # in turn, and on the cluster: the same summaries
        # in turn in this process (`cli`): the shifts take a second, a fresh interpreter ten
        ran = cli("--artifacts", ref, *compare[:1], root / name, *compare[1:], "--ray", "off")
        assert ran.returncode == 0, ran.stderr
    doomed = cluster.worker()                               # a second worker node, to be killed mid-run
    p = subprocess.Popen([sys.executable, "-m", "pipeline", "--artifacts", killed, compare[0], root / "tiny_a",
                          *compare[1:], "--ray", cluster.address], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    deadline, busy = time.monotonic() + 300, False
    while not busy and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
        busy = running_task_in(doomed)
    assert busy and p.poll() is None, f"no task ran on the doomed node while the compare ran: {p.communicate()}"
    cluster.kill(doomed)                                    # its raylet and the worker running a shift, at once
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    sim = "tiny_a/sim"
    assert (killed / sim / "compare.md").read_text() == (ref / sim / "compare.md").read_text()
    assert summaries(killed / sim) == summaries(ref / sim) and len(summaries(ref / sim)) == 10
    joined = cli("--artifacts", killed, compare[0], root / "tiny_b", *compare[1:], "--ray", cluster.address)
    assert joined.returncode == 0, joined.stderr           # the cluster, one node short, takes the next layout
    assert summaries(killed / "tiny_b/sim") == summaries(ref / "tiny_b/sim")


@pytest.mark.slow
@RAY_TESTS
def test_pretraining_labelled_on_a_cluster_trains_the_weights_of_labelling_in_process(cli, tmp_path, cluster):
    ranges = {"aisles": [2, 2], "slots_per_face": [6, 6], "slot_pitch": [1.0, 1.2], "aisle_width": [1.6, 2.0],
              "rack_depth": [0.8, 0.8], "cross_aisles": [0, 0], "open_floor": [0, 0], "cell_size": [0.3, 0.3],
              "degraded": [0, 0]}
    cards = {}
    for ray in ("off", cluster.address):
        out = tmp_path / ("off" if ray == "off" else "on")
        out.mkdir()
        (out / "layout.yaml").write_text(
            "train: {channels: 8, dilations: [1, 2], head: 16, floor_batch_size: 32, pending_mix: [3, 5], "
            "fleet_mix: [2, 4], threads: 1, threads_from_load: false}\n"
            f"pretrain: {{floors: 3, heldout: 1, epochs: 3, states: 64, test_states: 50, ranges: {json.dumps(ranges)}, irregular_share: 0}}\n")
        r = cli("pretrain", out, "--ray", ray)
        assert r.returncode == 0, r.stderr
        cards[ray] = json.loads((out / "card.json").read_text())
    off, on = cards["off"], cards[cluster.address]
    assert on["model_sha256"] == off["model_sha256"] and on["heldout"] == off["heldout"]
    assert len(on["curves"]["label_seconds"]) == 3
