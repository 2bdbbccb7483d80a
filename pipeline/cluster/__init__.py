"""Fan-out on Ray: the one place that starts or joins Ray, submits work as tasks, collects the results and
reports progress. What it runs are plain functions of the product (onboard.run_one, ...), which know nothing
of Ray; `--ray off` runs the same functions one after the other in this process.

`ray` is the `--ray` flag: "auto" starts a local Ray with this machine's cores when there are two tasks or
more (one task runs in process: Ray's start-up would only add to it), "off" never starts one, anything else
is the address of a running cluster to join (`ray start --head` prints it: "HOST:6379"). A task that raises
comes back as a Done with its error (the others go on); a task whose worker dies is retried by Ray
(`RETRIES` times), which the functions allow because each resumes what a killed run left (layout locks,
checkpoints, stamps). Results come back in the order the work was given, whatever order it finished in.
"""
from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass
from typing import Any, Callable

from ..core.progress import bar as progress_bar

RETRIES = 2              # a task's reruns after its worker died (Ray's max_retries)


@dataclass(frozen=True)
class Done:
    """One task's outcome: its value, or the one-line error it raised; its wall seconds."""
    name: str
    value: Any = None
    error: str | None = None
    seconds: float = 0.0


def one_line(exc: BaseException) -> str:
    """`Kind: first line of the message` (the kind alone for an empty message)."""
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__


def timed(fn: Callable, name: str, *args) -> Done:
    """fn(*args) as a Done: an exception becomes its message, so one task's failure is not the others'."""
    t0 = time.perf_counter()
    try:
        return Done(name, fn(*args), None, time.perf_counter() - t0)
    except Exception as exc:               # noqa: BLE001 - any task's error is reported, not raised
        return Done(name, None, one_line(exc), time.perf_counter() - t0)


def fan_out(fn: Callable, work: list[tuple], names: list[str], ray: str = "auto", what: str = "tasks",
            progress: bool = True) -> list[Done]:
    """fn(*args) for every args of `work`, as Ray tasks or in process (see the module docstring); a Done per
    item, in `work`'s order."""
    if ray == "auto" and len(work) < 2:
        ray = "off"
    with session(ray) as on_ray:
        return Submitted(fn, work, names, on_ray).results(what, progress)


@contextlib.contextmanager
def session(ray: str):
    """Ray started ("auto") or joined (an address) for what runs inside, and shut down after unless it was
    running already; "off": nothing. Yields whether Submitted work goes to Ray."""
    if ray == "off":
        yield False
        return
    import ray as ray_lib
    started_here = not ray_lib.is_initialized()
    if started_here:
        start(ray_lib, ray)
    try:
        yield True
    finally:
        if started_here:
            ray_lib.shutdown()


class Submitted:
    """fn(*args) for every args of `work`, handed to Ray now (inside a session that yielded True), collected
    later by results(); in process (False), run when results() is called. So a caller can submit the next
    piece of work before it does its own (pretraining labels an epoch ahead while it trains)."""

    def __init__(self, fn: Callable, work: list[tuple], names: list[str], on_ray: bool):
        self.fn, self.work, self.names, self.refs = fn, work, names, None
        if on_ray:
            import ray as ray_lib
            task = ray_lib.remote(num_cpus=1, max_retries=RETRIES)(timed)
            self.refs = [task.remote(fn, name, *args) for args, name in zip(work, names)]

    def results(self, what: str = "tasks", progress: bool = False) -> list[Done]:
        """A Done per item, in `work`'s order, whatever order they finished in."""
        if self.refs is None:
            with progress_bar(None, progress, total=len(self.work), desc=f"  {what}", unit="task", leave=False) as bar:
                out = []
                for args, name in zip(self.work, self.names):
                    out.append(timed(self.fn, name, *args))
                    bar.update()
            return out
        import ray as ray_lib
        order = {ref: k for k, ref in enumerate(self.refs)}
        done: list[Done | None] = [None] * len(self.refs)
        pending = list(self.refs)
        with progress_bar(None, progress, total=len(pending), desc=f"  {what} on Ray", unit="task",
                          leave=False) as bar:
            while pending:
                ready, pending = ray_lib.wait(pending, num_returns=1)
                for ref in ready:
                    k = order[ref]
                    try:
                        done[k] = ray_lib.get(ref)
                    except Exception as exc:          # noqa: BLE001 - a task lost past its retries
                        done[k] = Done(self.names[k], None, one_line(exc))
                    bar.update()
        return done


def start(ray_lib, ray: str) -> None:
    """ray.init: a local instance with the cores this process may use ("auto"), or the cluster at the address
    given. Workers run this interpreter and import the package as installed (`make setup`'s editable install;
    on a cluster, the same checkout and .venv path on every node: docs/cluster.md)."""
    if ray == "auto":
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        # "local": a new instance of this process's own, never the cluster a `ray start` on this machine left
        # its address for (ray.init() without an address joins that one, and refuses num_cpus then)
        ray_lib.init(address="local", num_cpus=cores, include_dashboard=False, log_to_driver=False)
    else:
        if "RAY_AUTH_MODE" not in os.environ and has_token():
            # Ray turns token authentication on for a cluster that `ray start --head` starts where a token is
            # (a local ray.init, --ray auto, writes one), but a driver joining by address sends it only in
            # token mode: without it the join fails ("Missing authorization header"). A cluster without
            # authentication takes a driver that sends one all the same. Ray reads the mode from the
            # environment into its config once, at import: refreshed here as Ray's own ray.init does.
            os.environ["RAY_AUTH_MODE"] = "token"
            try:
                from ray._raylet import Config
                Config.initialize("")
            except (ImportError, AttributeError):      # another Ray: the environment alone
                pass
        ray_lib.init(address=ray, log_to_driver=False)


def has_token() -> bool:
    """Whether this machine has a Ray authentication token where Ray looks for one (docs: token-auth)."""
    path = os.environ.get("RAY_AUTH_TOKEN_PATH") or os.path.expanduser("~/.ray/auth_token")
    return bool(os.environ.get("RAY_AUTH_TOKEN")) or os.path.isfile(path)
