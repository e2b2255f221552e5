"""Scaling rows of ``make bench``: time and peak memory against the size of the data, and the growth
exponent (the slope of log time over log size; 1 = linear).

    .venv/bin/python benchmarks/scaling.py                    # every row, default sizes
    .venv/bin/python benchmarks/scaling.py --rows read,study --max-seconds 120

Rows (each size runs in a fresh interpreter, so that its peak resident memory is its own):

- ``read``: :func:`robacc.io.read_measurements` of a Measurements CSV of n shots (``point, cycle,
  x_mm, y_mm, z_mm``, 30 cycles per point), written first and not timed; peak memory beside the
  file's size.
- ``assess`` / ``assess-full``: the whole ``robacc assess`` command, method ``joint`` / ``full``
  (reading both CSVs, screening and gates, the fit, report.json/md/html written) at n poses x 3
  cycles (``benchmarks/scale_assess.py``); the reading share in the note.
- ``calibrate``: ``benchmarks/scale_calibrate.py`` (calibrate + validate) at n joint/measurement
  pairs.
- ``study``: :func:`robacc.studies.monte_carlo.run_study` (joint method, P1-P5 and P1-P9) at n
  trials on every core (``benchmarks/scale_study.py``; CPU time includes the workers').

A size that takes longer than ``--max-seconds`` is stopped and shown as such (the larger sizes of
that row are then skipped). The machine may be shared: the load average at the start of each size
and the process's CPU time are recorded beside the wall time. Results go to ``scaling.json`` and
into the section of ``results.md`` between the scaling markers.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
SIZES = {
    "read": (10**4, 10**5, 10**6),
    "assess": (10**3, 10**4, 10**5, 10**6),
    "assess-full": (10**3, 10**4, 10**5, 10**6),
    "calibrate": (10**3, 10**4, 10**5, 10**6),
    "study": (10**4, 10**5, 10**6),
}
UNITS = {
    "read": "shots",
    "assess": "poses",
    "assess-full": "poses",
    "calibrate": "pairs",
    "study": "trials",
}
BEGIN = "<!-- scaling rows: benchmarks/scaling.py -->"
END = "<!-- end of scaling rows -->"


def _peak_mb() -> float:
    """Peak resident memory of this process [MB]: VmHWM, which exec resets (ru_maxrss of a child
    starts from its parent's at the fork)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _write_measurements_csv(path: Path, n: int, seed: int = 0) -> None:
    """n shots, 30 cycles per point, written in chunks (the writer is not what is measured)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("point,cycle,x_mm,y_mm,z_mm\n")
        for start in range(0, n, 100_000):
            idx = np.arange(start, min(n, start + 100_000))
            xyz = rng.normal(0.0, 500.0, (len(idx), 3))
            fh.write(
                "".join(
                    f"P{i // 30 + 1},{i % 30 + 1},{x:.6f},{y:.6f},{z:.6f}\n"
                    for i, (x, y, z) in zip(idx.tolist(), xyz.tolist(), strict=True)
                )
            )


def measure_read(n: int) -> dict[str, Any]:
    from robacc.io import read_measurements

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.csv"
        _write_measurements_csv(path, n)
        size_mb = path.stat().st_size / 2**20
        # the writer's peak is not the reader's: measure the reader in a fresh interpreter
        code = (
            "import json, time, sys\n"
            f"sys.path.insert(0, {str(HERE)!r})\n"
            "from scaling import _peak_mb\n"
            "from robacc.io import read_measurements\n"
            "base = _peak_mb()\n"
            "c0 = time.process_time(); t0 = time.perf_counter()\n"
            "m = read_measurements(sys.argv[1])\n"
            "t1 = time.perf_counter(); c1 = time.process_time()\n"
            "peak = _peak_mb()\n"
            "print(json.dumps({'s': t1 - t0, 'cpu_s': c1 - c0, 'peak_mb': peak, "
            "'import_peak_mb': base, 'rows': len(m)}))\n"
        )
        del read_measurements
        p = subprocess.run(
            [sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True
        )
        r: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    assert r["rows"] == n
    r["file_mb"] = round(size_mb, 1)
    r["memory_over_file"] = round((r["peak_mb"] - r["import_peak_mb"]) / size_mb, 2)
    return r


def measure_assess(n: int, method: str = "joint") -> dict[str, Any]:
    """The whole ``robacc assess`` command (read, screen, fit, report.json/md/html) at n poses x 3
    cycles, in a fresh process (``scale_assess.scale_cli``); the reading share beside it."""
    sys.path.insert(0, str(HERE))
    from scale_assess import scale_cli

    with tempfile.TemporaryDirectory() as d:
        r = scale_cli(n, method=method, html=True, folder=Path(d))
    return {"s": r["wall_s"], "cpu_s": r["cpu_s"], "peak_mb": r["peak_mb"], "detail": r}


def measure_assess_full(n: int) -> dict[str, Any]:
    return measure_assess(n, method="full")


def measure_calibrate(n: int) -> dict[str, Any]:
    sys.path.insert(0, str(HERE))
    from scale_calibrate import measure_fit

    r = measure_fit(n)
    return {"s": r["fit_s"], "cpu_s": r["fit_cpu_s"], "peak_mb": r["peak_mb"], "detail": r}


def measure_study(n: int) -> dict[str, Any]:
    """``run_study`` (joint method, P1-P5 and P1-P9) on every core (``scale_study._one``): CPU time
    of the main process and its workers."""
    sys.path.insert(0, str(HERE))
    from scale_study import _one

    r = _one(n, (5, 9), None)
    return {"s": r["s"], "cpu_s": r["cpu_s"], "peak_mb": r["peak_mb"], "detail": r}


MEASURE = {
    "read": measure_read,
    "assess": measure_assess,
    "assess-full": measure_assess_full,
    "calibrate": measure_calibrate,
    "study": measure_study,
}


def run_one(row: str, n: int, max_seconds: float) -> dict[str, Any]:
    """One size of one row in a fresh interpreter (one BLAS thread, as the library runs)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    # its own session, so that a timeout stops the size's helpers (a study's workers) with it
    proc = subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--one", row, str(n)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    try:
        stdout, stderr = proc.communicate(timeout=max_seconds)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return {"row": row, "n": n, "status": f"stopped after {max_seconds:g} s", "load": load}
    p = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["?"])[-1]
        return {"row": row, "n": n, "status": f"failed: {tail[:200]}", "load": load}
    r: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    r.update(row=row, n=n, status="ok", load=round(load, 1), wall_s=time.perf_counter() - t0)
    return r


def growth_exponent(records: list[dict[str, Any]], key: str = "cpu_s") -> float | None:
    """Least-squares slope of log(time) over log(n), over the finished sizes with time >= 0.05 s.

    ``key``: ``"cpu_s"`` (the default: on a shared machine the process's CPU time is the steadier
    number) or ``"s"`` (wall time).
    """
    pts = [(r["n"], r[key]) for r in records if r["status"] == "ok" and r[key] >= 0.05]
    if len(pts) < 2:
        return None
    x = [math.log(n) for n, _ in pts]
    y = [math.log(s) for _, s in pts]
    mx, my = sum(x) / len(x), sum(y) / len(y)
    sxx = sum((a - mx) ** 2 for a in x)
    return sum((a - mx) * (b - my) for a, b in zip(x, y, strict=True)) / sxx


def table(results: dict[str, list[dict[str, Any]]]) -> list[str]:
    lines = [
        BEGIN,
        "## Scaling (time and peak memory against the data size)",
        "",
        "`benchmarks/scaling.py`; each size in a fresh interpreter, one BLAS thread; wall time, "
        "the process's CPU time, peak resident memory, and the 1-minute load average when the size "
        "started (the machine may be shared). Growth exponent: slope of log time over log size "
        "(CPU time, the steadier number on a shared machine; wall beside it).",
        "",
        "| row | size | time | CPU | peak memory | load | note |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for row, recs in results.items():
        for r in recs:
            size = f"{r['n']:.0e}".replace("e+0", "e").replace("1e", "10^") + f" {UNITS[row]}"
            if r["status"] != "ok":
                lines.append(f"| {row} | {size} | - | - | - | {r['load']:.1f} | {r['status']} |")
                continue
            note = ""
            if row == "read":
                note = f"{r['file_mb']} MB file, memory {r['memory_over_file']}x the file"
            elif row.startswith("assess"):
                note = f"reading the CSVs {r['detail']['read_cpu_s']:.2f} s CPU"
            elif row == "study":
                note = f"{r['detail']['mode']} statistics"
            lines.append(
                f"| {row} | {size} | {r['s']:.2f} s | {r['cpu_s']:.2f} s | "
                f"{r['peak_mb']:.0f} MB | {r['load']:.1f} | {note} |"
            )
        k, kw = growth_exponent(recs), growth_exponent(recs, "s")
        if k is not None and kw is not None:
            lines.append(f"| {row} | growth exponent | wall {kw:.2f} | {k:.2f} | | | |")
    lines.append(END)
    return lines


def update_results_md(lines: list[str], path: Path) -> None:
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    block = "\n".join(lines) + "\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1].lstrip("\n")
        text = head + block + ("\n" + tail if tail else "")
    else:
        text = text.rstrip("\n") + "\n\n" + block
    path.write_text(text, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default=",".join(SIZES), help="comma-separated rows")
    ap.add_argument("--max-seconds", type=float, default=300.0, help="per size")
    ap.add_argument("--out", type=Path, default=HERE, help="folder of scaling.json, results.md")
    ap.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--table-only", action="store_true", help="redo the table from scaling.json")
    a = ap.parse_args(argv)
    if a.table_only:
        saved = json.loads((a.out / "scaling.json").read_text(encoding="utf-8"))
        lines = table({row: v["records"] for row, v in saved.items()})
        update_results_md(lines, a.out / "results.md")
        print("\n".join(lines))
        return 0
    if a.one:
        row, n = a.one[0], int(a.one[1])
        r = MEASURE[row](n)
        r.setdefault("peak_mb", _peak_mb())
        print(json.dumps(r))
        return 0
    results: dict[str, list[dict[str, Any]]] = {}
    for row in a.rows.split(","):
        results[row] = []
        for n in SIZES[row]:
            r = run_one(row, n, a.max_seconds)
            results[row].append(r)
            print(json.dumps({k: v for k, v in r.items() if k != "detail"}), flush=True)
            if r["status"] != "ok":
                break
    doc = {
        row: {
            "records": recs,
            "growth_exponent_cpu": growth_exponent(recs),
            "growth_exponent_wall": growth_exponent(recs, "s"),
        }
        for row, recs in results.items()
    }
    (a.out / "scaling.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    lines = table(results)
    update_results_md(lines, a.out / "results.md")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
