"""``escp-drake bench --ray``: the trials as Ray tasks on a real local cluster.

The cluster runs inside a network namespace of its own (``unshare -n``, loopback only): Ray binds
to every interface and advertises the machine's address, and its traffic must stay on this
machine. In it: a head with 2 CPUs, a 4-trial spacecraft bench whose records must equal a local
run's (times aside), a run whose Ray worker is killed mid-trial (that trial "crashed" with Ray's
reason, the others as in the local run, and no trial process left behind), and a run stopped by
SIGTERM and resumed (exit 143, the finished trials kept, the resumed run the same records), and
a scene given as a path only the submitting side can read (relative to its folder), shipped.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from escp_drake.robots.scene import SCENES_DIR

pytest.importorskip("ray", reason="the Ray tests need the extra [cluster] (ray==2.61.0)")

BIN = Path(sys.executable).parent
SEED = 7  # the benchmark seed of every run here


def _namespaces_work() -> bool:
    try:
        return subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not _namespaces_work(), reason="needs `unshare -n` (root) to keep Ray on loopback"),
]

# the cluster's life, inside the namespace: $1 is the work folder
_SCRIPT = r"""
set -u
ip link set lo up
export HOME="$1/home" RAY_USAGE_STATS_ENABLED=0
mkdir -p "$HOME"
RAY="{bin}/ray"
BENCH="{bin}/escp-drake bench spacecraft --seed {seed} --methods escp --ray 127.0.0.1:6379"
"$RAY" get-auth-token --generate > "$1/token.log" 2>&1
"$RAY" start --head --num-cpus 2 --disable-usage-stats --node-ip-address 127.0.0.1 \
    --include-dashboard=false --temp-dir "$1/r" > "$1/start.log" 2>&1 || {{ echo "ray start failed"; exit 3; }}

# 1. the same bench as the local run
$BENCH --trials 4 --out "$1/ray" > "$1/ray.log" 2>&1
echo "same rc=$?"

# 2. a worker killed mid-trial
$BENCH --trials 6 --out "$1/kill" > "$1/kill.log" 2>&1 &
pid=$!
{python} - > "$1/killed" <<'PY'
import os, signal, subprocess, time
# a Ray worker that is running a trial: a ray::_trial_on_worker whose child is its trial process
for _ in range(2400):
    ps = subprocess.run(["ps", "-eo", "pid=,ppid=,args="], capture_output=True, text=True).stdout
    rows = [r.split(None, 2) for r in ps.splitlines() if "ray::_trial_on_worker" in r]
    pids = {{r[0] for r in rows}}
    workers = {{r[1] for r in rows if r[1] in pids}}
    if workers:
        worker = sorted(workers)[0]
        children = [r[0] for r in rows if r[1] == worker]
        os.kill(int(worker), signal.SIGKILL)
        print(worker, *children)
        break
    time.sleep(0.025)
PY
wait $pid
echo "kill rc=$?"

# 3. SIGTERM after the first finished trial, then --resume
$BENCH --trials 8 --out "$1/term" > "$1/term.log" 2>&1 &
pid=$!
for i in $(seq 1 2400); do
  [ -s "$1/term/results.jsonl" ] && break
  sleep 0.05
done
kill -TERM $pid
wait $pid
echo "term rc=$?"
$BENCH --trials 8 --out "$1/term" --resume > "$1/resume.log" 2>&1
echo "resume rc=$?"

# 4. a scene given as a relative path, which only the submitting side can read: shipped
(cd "$1/scenes" && $BENCH --trials 2 --scene corner.json --out "$1/scene" > "$1/scene.log" 2>&1)
echo "scene rc=$?"

"$RAY" stop --force > "$1/stop.log" 2>&1
"""


def _records(folder: Path) -> dict:
    rows = [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines() if line.strip()]
    return {(r["method"], r["trial"]): r for r in rows}


def _same(a: dict, b: dict) -> dict:
    """The fields where two records of one trial differ, times aside."""
    return {k: (a.get(k), b.get(k)) for k in set(a) | set(b) if k != "solve_time_s" and a.get(k) != b.get(k)}


def test_bench_on_a_ray_cluster_matches_the_local_run_and_survives_a_lost_worker(tmp_path: Path) -> None:
    local = tmp_path / "local"
    run = subprocess.run(
        [str(BIN / "escp-drake"), "bench", "spacecraft", "--trials", "8", "--seed", str(SEED)]
        + ["--methods", "escp", "--jobs", "2", "--out", str(local)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stderr
    reference = _records(local)
    # Ray's socket paths must stay short: a work folder right under /tmp
    work = Path(tempfile.mkdtemp(prefix="escp_ray_", dir="/tmp"))
    try:
        (work / "scenes").mkdir()
        shutil.copy(SCENES_DIR / "iss_module.json", work / "scenes" / "corner.json")
        scene_local = tmp_path / "scene_local"
        run = subprocess.run(
            [str(BIN / "escp-drake"), "bench", "spacecraft", "--trials", "2", "--seed", str(SEED)]
            + ["--methods", "escp", "--scene", "corner.json", "--out", str(scene_local)],
            capture_output=True,
            text=True,
            timeout=900,
            cwd=work / "scenes",
        )
        assert run.returncode == 0, run.stderr
        script = work / "cluster.sh"
        script.write_text(_SCRIPT.format(bin=BIN, seed=SEED, python=sys.executable))
        out = subprocess.run(
            ["unshare", "-n", "bash", str(script), str(work)], capture_output=True, text=True, timeout=1200
        )
        log = (
            out.stdout
            + out.stderr
            + "".join(f"\n--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(work.glob("*.log")))
        )
        assert "same rc=0" in out.stdout, log

        ray_records = _records(work / "ray")
        assert len(ray_records) == 4, log
        for key, record in ray_records.items():
            assert not _same(record, reference[key]), (key, _same(record, reference[key]))

        # the lost worker: its trial crashed with Ray's reason, the others are the local run's
        assert "kill rc=0" in out.stdout, log
        killed = _records(work / "kill")
        assert len(killed) == 6, log
        crashed = [r for r in killed.values() if r["status"] == "crashed"]
        assert len(crashed) == 1, [r["status"] for r in killed.values()]
        assert "WorkerCrashedError" in crashed[0]["message"] and crashed[0]["success"] is False
        for key, record in killed.items():
            if record["status"] != "crashed":
                assert not _same(record, reference[key]), (key, _same(record, reference[key]))
        # the trial process the worker had forked went with it (ps reads the host's processes)
        worker, *children = (work / "killed").read_text().split()
        assert children, "the killed worker had forked no trial process"
        alive = subprocess.run(["ps", "-o", "pid=", "-p", ",".join(children)], capture_output=True, text=True)
        assert not alive.stdout.strip(), f"trial processes {alive.stdout.split()} outlived their worker"

        # SIGTERM: exit 143 with the finished trials kept; --resume completes them identically
        assert "term rc=143" in out.stdout, log
        assert "resume rc=0" in out.stdout, log
        resumed = _records(work / "term")
        assert len(resumed) == 8, log
        for key, record in resumed.items():
            assert not _same(record, reference[key]), (key, _same(record, reference[key]))

        # the shipped scene: the worker read the submitter's file
        assert "scene rc=0" in out.stdout, log
        shipped, expected = _records(work / "scene"), _records(scene_local)
        assert len(shipped) == 2 and all(r["status"] != "error" for r in shipped.values()), shipped
        for key, record in shipped.items():
            assert not _same(record, expected[key]), (key, _same(record, expected[key]))
    finally:
        # whatever of this cluster is left after a failure (its processes name the work folder)
        subprocess.run(["pkill", "-9", "-f", str(work)], capture_output=True, timeout=60)
        shutil.rmtree(work, ignore_errors=True)
