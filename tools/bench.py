#!/usr/bin/env python3
"""pantilt benchmarks: one command, one table, every figure beside its anchor measured in the same run.

    python tools/bench.py [--quick] [--json FILE] [--only SECTION ...]

Sections (tools/benchmarks/*.py, each ``run(quick) -> list[Row]``): quaternion operations against scipy and
bare numpy; kinematics (solve, solve_many) against scipy and bare numpy; the emulator's own cost; the bus
(the 2-servo control cycle through the driver against the naive per-servo loop and the wire-time floor); the
controller (tracking rate and latency; the cycle at 57600 bps and 4 Mbps); the CLI's cold start.

Each row: the median of repeated runs with their spread (p10-p90); rates in Hz (the spread in Hz too);
computed figures (wire-time floors) marked "computed". The ratio compares a row with its anchor in the same
section: "x faster" > 1 means the row is faster than the anchor. The header names the machine and its load
average at the start and the end: on a shared machine, figures taken under load are slower and noisier (the
ratios less so, since rows and anchors run side by side).

--quick: fewer repeats and smaller batches (under a minute); the full run takes a few minutes.
--json FILE: the machine info and every row (times in seconds) as JSON.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import json
import os
import pkgutil
import platform
import sys
import time
import traceback
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmarks._timing import Row

# The report's order, following the data's flow; sections not named here come after, alphabetically.
ORDER = ("quaternion", "kinematics", "geo", "emulator", "bus", "controller", "loop", "mavlink", "cli")


def _fmt_time(seconds: float) -> str:
    if seconds < 1e-6:
        return f"{seconds * 1e9:8.1f} ns"
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.2f} µs"
    if seconds < 1:
        return f"{seconds * 1e3:8.2f} ms"
    return f"{seconds:8.3f} s "


def _fmt(row: Row) -> str:
    s = row.stat
    if row.unit == "Hz":
        value = f"{1 / s.median:10.0f} Hz"
        spread = "computed" if s.computed else f"{1 / s.p90:.0f}-{1 / s.p10:.0f}"
    elif row.unit != "s":  # a figure in its own unit (°/s, say): the stat holds it as it is
        value = f"{s.median:10.3f} {row.unit}"
        spread = "computed" if s.computed else f"{s.p10:.3f}-{s.p90:.3f}"
    else:
        value = _fmt_time(s.median)
        spread = "computed" if s.computed else f"{_fmt_time(s.p10).strip()}-{_fmt_time(s.p90).strip()}"
    return f"{value}  ({spread})"


def sections() -> list[str]:
    import benchmarks

    found = {m.name for m in pkgutil.iter_modules(benchmarks.__path__) if not m.name.startswith("_")}
    return [n for n in ORDER if n in found] + sorted(found - set(ORDER))


def _cpu_model() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown CPU"
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("model name", "Model", "Hardware") and value.strip():
            return value.strip()
    return platform.processor() or "unknown CPU"


def _load() -> tuple[float, float, float] | None:
    try:
        return os.getloadavg()
    except OSError:
        return None


def _versions() -> dict[str, str]:
    out = {"python": f"{platform.python_implementation()} {platform.python_version()}"}
    for name in ("pantilt", "numpy", "scipy", "dynamixel_sdk", "serial"):
        try:
            from importlib.metadata import version

            dist = {"dynamixel_sdk": "dynamixel-sdk", "serial": "pyserial"}.get(name, name)
            out[name] = version(dist)
        except Exception:  # not installed, or no metadata: say so rather than fail the report
            out[name] = "-"
    return out


def machine_info() -> dict[str, Any]:
    """What the figures were taken on: CPU model, cores (and the ones this process may use), the platform."""
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 0
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "machine": platform.machine(),
        "system": f"{platform.system()} {platform.release()}",
        "versions": _versions(),
    }


def _fmt_load(load: tuple[float, float, float] | None) -> str:
    return "n/a" if load is None else " ".join(f"{x:.2f}" for x in load)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repeats and smaller batches (under a minute)")
    parser.add_argument("--json", metavar="FILE", help="also write the machine info and every row as JSON")
    parser.add_argument("--only", nargs="+", metavar="SECTION", choices=sections(), help="run these sections")
    args = parser.parse_args()

    info = machine_info()
    started = datetime.datetime.now().astimezone()
    load_start = _load()
    t_start = time.perf_counter()
    rows: list[Row] = []
    failed: dict[str, str] = {}
    durations: dict[str, float] = {}
    for name in args.only or sections():
        t0 = time.perf_counter()
        try:
            module = importlib.import_module(f"benchmarks.{name}")
            rows.extend(module.run(args.quick))
        except Exception as exc:  # one broken section must not lose the others' figures
            traceback.print_exc()
            failed[name] = f"{type(exc).__name__}: {exc}"
        durations[name] = time.perf_counter() - t0
        print(f"# {name}: {durations[name]:.1f} s", file=sys.stderr, flush=True)
    total = time.perf_counter() - t_start
    load_end = _load()

    versions = info["versions"]
    print(f"pantilt benchmarks - {'quick' if args.quick else 'full'} run, {started:%Y-%m-%d %H:%M %Z}, {total:.0f} s")
    print(
        f"machine: {info['cpu']}, {info['cores']} cores ({info['cores_usable']} usable), {info['machine']}, "
        f"{info['system']}"
    )
    print("versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()))
    print(f"load average (1/5/15 min): {_fmt_load(load_start)} at start, {_fmt_load(load_end)} at end")
    cores = info["cores_usable"] or 1
    if load_start is not None and load_end is not None and max(load_start[0], load_end[0]) > 0.5 * cores:
        print("note: the machine was busy (load above half its cores): absolute figures are pessimistic")
    print("columns: median (p10-p90 of the repeats); ratio = anchor's time / row's time (> 1: row faster)")

    width = max(len(r.name) for r in rows) if rows else 10
    by_key = {(r.section, r.name): r for r in rows}
    current = None
    for row in rows:
        if row.section != current:
            current = row.section
            print(f"\n[{current}]")
        ratio = ""
        anchor = by_key.get((row.section, row.anchor)) if row.anchor else None
        if anchor is not None:
            ratio = f"  {anchor.stat.median / row.stat.median:6.2f}x vs {row.anchor}"
        note = f"  {row.note}" if row.note else ""
        print(f"  {row.name:<{width}}  {_fmt(row)}{ratio}{note}")
    for name, why in failed.items():
        print(f"\n[{name}]\n  FAILED: {why}")
    if args.json:
        report = {
            "mode": "quick" if args.quick else "full",
            "started": started.isoformat(timespec="seconds"),
            "duration_s": total,
            "machine": info,
            "load_average": {"start": load_start, "end": load_end},
            "section_duration_s": durations,
            "failed": failed,
            "rows": [r.as_dict() for r in rows],
        }
        Path(args.json).write_text(json.dumps(report, indent=2, ensure_ascii=False) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
