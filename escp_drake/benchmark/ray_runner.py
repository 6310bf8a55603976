"""The benchmark's trials as Ray tasks on a cluster (``escp-drake bench ... --ray ADDRESS``).

Each trial is one Ray task with one CPU that calls :func:`escp_drake.benchmark.harness.run_trial`
on its worker, so a trial there is what it is here: a process of its own with the time limit and
the kill at its deadline. The submitting side is ``run_benchmark``'s own loop; only the call
that runs a trial differs (:meth:`RayTrials.run`), so the stream, resume, interrupts and the
summary are one code path for both runners.

What reaches the workers:
- the package itself, shipped as a Ray ``py_modules`` entry of the runtime environment, so the
  workers run the submitting side's code (they need Drake and the other dependencies installed);
- a scene given as a file path, shipped as its text in the task's arguments and written to the
  worker's temporary folder under the same file name (its stem names the scene).

A task whose worker or node is lost is that trial's failure: status "crashed", with Ray's reason
in the message; tasks are never retried (``max_retries=0``), so a trial runs at most once.
Ray is imported only here, and only when a run asks for it.
"""

from __future__ import annotations

import os
import socket
import tempfile
import threading
from pathlib import Path
from typing import Optional

_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs Ray: pip install 'escp_drake[cluster]' (or pip install ray==2.61.0)") from None
    return ray


CONNECT_TIMEOUT = 10.0  # s: a head that does not answer a TCP connection within this is not there


# HTTP/2's client connection preface and an empty SETTINGS frame: a gRPC server (Ray's GCS) answers
# with a SETTINGS frame of its own (frame type 4, the fourth byte of its header)
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def check_reachable(address: str) -> None:
    """ValueError unless a HOST:PORT address accepts a TCP connection and answers HTTP/2 as a gRPC
    server (Ray's GCS) does, each within CONNECT_TIMEOUT: Ray's own client retries an address that
    does not answer, or a port that is not Ray's, for minutes."""
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--ray {address!r}: give HOST:PORT of a Ray head (e.g. 10.0.0.5:6379), 'auto' or 'local'")
    try:
        conn = socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT)
    except OSError as exc:
        raise ValueError(f"--ray {address!r}: no Ray head answers there ({exc.strerror or exc})") from None
    try:
        conn.sendall(_H2_PREFACE)
        header = b""
        while len(header) < 9:
            chunk = conn.recv(9 - len(header))
            if not chunk:
                break
            header += chunk
    except OSError as exc:  # socket.timeout among them
        header = b""
        why = f"no answer within {CONNECT_TIMEOUT:g} s" if isinstance(exc, socket.timeout) else str(exc)
    else:
        why = "it closed the connection" if len(header) < 9 else "its answer is not HTTP/2"
    finally:
        conn.close()
    if len(header) < 9 or header[3] != 4:
        raise ValueError(f"--ray {address!r}: the port is open but is not a Ray head's ({why})")


def _trial_on_worker(args: tuple, scene_file: Optional[tuple[str, str]]) -> dict:
    """The task's body: ``run_trial(*args)``, with the shipped scene written where it can be read."""
    from .harness import run_trial

    if scene_file is None:
        return run_trial(*args)
    name, text = scene_file
    with tempfile.TemporaryDirectory(prefix="escp_drake_scene_") as folder:
        path = Path(folder) / name
        path.write_text(text)
        robot, method, trial, seed, _, *rest = args
        return run_trial(robot, method, trial, seed, str(path), *rest)


class RayTrials:
    """A connection to a Ray cluster that runs trials, and the tasks it has in flight.

    ``address``: a Ray address ("auto" for the cluster this machine belongs to, "HOST:PORT" for
    a head node, "local" to start a private one-node cluster for this run only)."""

    def __init__(self, address: str):
        if not isinstance(address, str) or not address.strip():
            raise ValueError(f"--ray {address!r}: give a Ray address, 'auto' or 'local'")
        address = address.strip()
        if address not in ("auto", "local") and not address.startswith("ray://"):
            check_reachable(address)
        ray = _ray()
        self._ray = ray
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no network beyond the cluster's
        runtime_env = {
            "py_modules": [str(_PACKAGE_DIR)],
            "excludes": ["__pycache__", "*.pyc"],
            "env_vars": {"RAY_USAGE_STATS_ENABLED": "0"},
        }
        options = dict(runtime_env=runtime_env, log_to_driver=False, configure_logging=False)
        if address == "local":
            options["include_dashboard"] = False
        try:
            ray.init(address=None if address == "local" else address, **options)
        except Exception as exc:  # Ray's own words: a wrong address, a cluster that refuses the token
            raise ValueError(f"--ray {address!r}: cannot connect: {type(exc).__name__}: {exc}") from None
        self._task = ray.remote(num_cpus=1, max_retries=0)(_trial_on_worker)
        self._live: set = set()
        self._lock = threading.Lock()
        self._scenes: dict = {}  # path -> (file name, text) of the scene files shipped

    def cpus(self) -> int:
        """The cluster's CPUs now (at least 1): the default number of trials in flight."""
        return max(int(self._ray.cluster_resources().get("CPU", 1)), 1)

    def run(self, *args) -> dict:
        """One trial's record, as ``run_trial(*args)`` returns it; a lost worker or node is a
        "crashed" record naming Ray's reason. Blocks until the task ends."""
        ray = self._ray
        ref = self._task.remote(args, self._shipped(args[4]))
        with self._lock:
            self._live.add(ref)
        try:
            return ray.get(ref)
        except ray.exceptions.RayError as exc:
            from .harness import crashed_record

            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            return crashed_record(
                args[1], args[2], args[3], f"the Ray task running the trial was lost ({type(exc).__name__}: {reason})"
            )
        finally:
            with self._lock:
                self._live.discard(ref)

    def _shipped(self, scene) -> Optional[tuple[str, str]]:
        """(file name, text) of a scene given as a file, read once per run; None for a scene name."""
        if not (isinstance(scene, str) and Path(scene).suffix == ".json" and Path(scene).is_file()):
            return None
        if scene not in self._scenes:
            self._scenes[scene] = (Path(scene).name, Path(scene).read_text())
        return self._scenes[scene]

    def cancel(self) -> None:
        """Stop every task in flight (an interrupt): their processes are killed."""
        with self._lock:
            refs = list(self._live)
        for ref in refs:
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # a task that has just finished cannot be cancelled: nothing to stop
                pass

    def close(self) -> None:
        self._ray.shutdown()
