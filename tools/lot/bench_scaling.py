#!/usr/bin/python3
"""Scaling of `gyro-sim lot --scheduler` from one Dask worker to two (a benchmark, not a test).

  /usr/bin/python3 tools/lot/bench_scaling.py [--gyro-sim build/bin/gyro-sim]
        [--lot config/lot-paper.toml] [--devices 300] [--batch 25] [--machines 1,4,16]
        [--cores-per-machine N] [--out out/lot-bench]

Runs the same lot (LOT with [lot] devices replaced by --devices) on a local cluster of
1 worker and then on a new one of 2 workers (dask-worker --nthreads 1 --no-nanny, a
dask-scheduler on the loopback; tools/lot/local_cluster.py), and once embedded on one
thread (gyro-sim lot --jobs 1) for the CPU time a device takes. Each Dask run's rows are
checked byte-identical to the embedded run's. It prints a table and writes
OUT/bench_scaling.json:

  t1, t2       the compute phase of each Dask run (lot_dask.py's own "N devices in T s":
               submit to last row) and the whole command's wall time (with Python's
               start, the local check of devices 0..3, the connection and lot-summary)
  scaling      t1 / t2 / 2 (1.0 is ideal; the lot study's target is >= 0.8), on the compute phase
  per core     devices / s / worker at 1 and 2 workers
  1e5 devices  the extrapolated compute time on one machine (all its cores as workers,
               at the 2-worker per-core rate) and on N machines (the same, x N: it
               assumes the scheduler is not the bottleneck, which holds while tasks/s
               stays in the low thousands; the table states the tasks/s it needs)

The cores here are shared with other work: the load average before and after is in the
JSON, and a loaded machine lowers the scaling. "cores got" is the CPU the workers and
their gyro-sim processes used over the compute phase (/proc: the workers' own time and
their reaped children's), divided by its wall time: 1.0 and 2.0 when the workers had
their cores to themselves; below that, the scaling measures the machine's load too.
"""
import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE = HERE.parent.parent
sys.path.insert(0, str(HERE))
from local_cluster import Cluster  # noqa: E402


def small_lot(src, dst, devices):
    text = Path(src).read_text()
    m = re.search(r"(?ms)^\[lot\]\s*$(.*?)(?=^\[|\Z)", text)
    if not m:
        sys.exit(f"bench_scaling: {src} has no [lot] table")
    body, n = re.subn(r"(?m)^devices\s*=.*$", f"devices = {devices}", m.group(1))
    if n == 0:
        body = f"\ndevices = {devices}" + body
    dst.write_text(text[:m.start(1)] + body + text[m.end(1):])
    return dst


def run(cmd, timeout):
    t0 = time.monotonic()
    p = subprocess.run([str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                       timeout=timeout)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        sys.exit(f"bench_scaling: {' '.join(map(str, cmd[:3]))} ... exit {p.returncode}\n{p.stderr[-3000:]}")
    return p, wall


def dask_run(a, lot, workers, out, reference):
    work = out / f"cluster{workers}"
    work.mkdir(parents=True, exist_ok=True)
    with Cluster(work) as cluster:
        cluster.start(workers=workers, timeout=90)
        names = [f"w{i}" for i in range(1, workers + 1)]
        cpu0 = [cluster.cpu_seconds(n) for n in names]
        cmd = [a.gyro_sim, "lot", lot, "--out", out / f"dask{workers}", "--scheduler", cluster.address]
        if a.batch:
            cmd += ["--batch", a.batch]
        p, wall = run(cmd, a.timeout)
        cpu1 = [cluster.cpu_seconds(n) for n in names]
    worker_cpu = sum(b[0] - a_[0] for a_, b in zip(cpu0, cpu1))
    gyro_cpu = sum(b[1] - a_[1] for a_, b in zip(cpu0, cpu1))
    m = re.search(r"lot-dask: (\d+) devices in (\d+) batches of (\d+)", p.stderr)
    t = re.search(r"lot-dask: \d+ devices in ([0-9.]+) s", p.stderr.split("batches of", 1)[1])
    if not m or not t:
        sys.exit(f"bench_scaling: no lot-dask figures in the run's stderr:\n{p.stderr[-2000:]}")
    rows = (out / f"dask{workers}" / "devices.csv").read_bytes()
    if rows != reference:
        sys.exit(f"bench_scaling: the {workers}-worker run's devices.csv differs from the embedded run's")
    compute = float(t.group(1))
    return {"workers": workers, "batches": int(m.group(2)), "batch": int(m.group(3)),
            "compute_s": compute, "command_wall_s": wall,
            "gyro_sim_cpu_s": gyro_cpu, "worker_cpu_s": worker_cpu,
            "cores_got": (gyro_cpu + worker_cpu) / compute}


def extrapolate(per_core_rate, cores, machines, batch):
    rows = []
    for n in machines:
        rate = per_core_rate * cores * n
        rows.append({"machines": n, "cores": cores * n, "devices_per_s": rate, "time_1e5_s": 1e5 / rate,
                     "tasks_per_s": rate / batch})
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gyro-sim", default=str(SOURCE / "build/bin/gyro-sim"))
    ap.add_argument("--lot", default=str(SOURCE / "config/lot-paper.toml"))
    ap.add_argument("--devices", type=int, default=300)
    ap.add_argument("--batch", type=int, default=25,
                    help="devices per task, the same in both runs (default 25: ~1 s a task; 0: lot_dask.py's "
                         "automatic size, which depends on the worker count)")
    ap.add_argument("--machines", default="1,4,16", help="machine counts to extrapolate to")
    ap.add_argument("--cores-per-machine", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default=str(SOURCE / "out/lot-bench"))
    ap.add_argument("--timeout", type=float, default=1800)
    a = ap.parse_args()
    a.gyro_sim = str(Path(a.gyro_sim).resolve())
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    lot = small_lot(a.lot, out / "lot.toml", a.devices)
    load0 = os.getloadavg()
    _, emb_wall = run([a.gyro_sim, "lot", lot, "--out", out / "embedded", "--jobs", "1"], a.timeout)
    reference = (out / "embedded/devices.csv").read_bytes()
    emb = json.loads((out / "embedded/summary.json").read_text()).get("run", {})
    r1 = dask_run(a, lot, 1, out, reference)
    r2 = dask_run(a, lot, 2, out, reference)
    load1 = os.getloadavg()
    n = a.devices
    for r in (r1, r2):
        r["devices_per_s"] = n / r["compute_s"]
        r["devices_per_s_per_core"] = n / r["compute_s"] / r["workers"]
    scaling = r1["compute_s"] / r2["compute_s"] / 2
    scaling_cmd = r1["command_wall_s"] / r2["command_wall_s"] / 2
    machines = [int(x) for x in a.machines.split(",") if x]
    ext = extrapolate(r2["devices_per_s_per_core"], a.cores_per_machine, machines, r2["batch"])
    result = {"devices": n, "lot": str(a.lot), "gyro_sim": a.gyro_sim,
              "embedded_jobs1": {"wall_s": emb_wall, "cpu_s_per_device": emb.get("cpu_s_per_device"),
                                 "devices_per_s": emb.get("devices_per_s")},
              "one_worker": r1, "two_workers": r2, "scaling": scaling, "scaling_whole_command": scaling_cmd,
              "target_scaling": 0.8, "meets_target": scaling >= 0.8,
              "cores_per_machine": a.cores_per_machine, "extrapolation_1e5": ext,
              "loadavg_before": load0, "loadavg_after": load1}
    (out / "bench_scaling.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"lot of {n} devices, batches of {r2['batch']} ({r2['batches']} tasks); rows identical to the embedded run's")
    print(f"embedded, 1 thread: {emb_wall:.2f} s, {emb.get('cpu_s_per_device', float('nan')):.4f} CPU s a device")
    print(f"{'workers':>8} {'compute s':>10} {'command s':>10} {'devices/s':>10} {'dev/s/core':>11} "
          f"{'gyro-sim CPU s':>15} {'worker CPU s':>13} {'cores got':>10}")
    for r in (r1, r2):
        print(f"{r['workers']:>8} {r['compute_s']:>10.2f} {r['command_wall_s']:>10.2f} {r['devices_per_s']:>10.1f} "
              f"{r['devices_per_s_per_core']:>11.1f} {r['gyro_sim_cpu_s']:>15.2f} {r['worker_cpu_s']:>13.2f} "
              f"{r['cores_got']:>10.2f}")
    print(f"scaling t1/t2/2 = {scaling:.3f} (whole command {scaling_cmd:.3f}); target >= 0.8: "
          f"{'met' if scaling >= 0.8 else 'NOT met'}; load average {load0[0]:.2f} -> {load1[0]:.2f}")
    print(f"1e5 devices at {r2['devices_per_s_per_core']:.1f} devices/s a core, {a.cores_per_machine} cores a machine:")
    for e in ext:
        print(f"  {e['machines']:>3} machine(s): {e['time_1e5_s']:>9.0f} s ({e['time_1e5_s'] / 3600:.2f} h), "
              f"{e['tasks_per_s']:.1f} tasks/s at the scheduler")
    print(f"json: {out / 'bench_scaling.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
