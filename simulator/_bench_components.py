"""``filwind bench components``: a string-only scene pays nothing for the contact code.

The same string-only scene (the paper's filament as a pinned taut string,
``_bench_work_precision.filament_scene``, 22 elements like the paper's mesh)
is timed in fresh interpreter processes in three configurations:

- ``absent``: the contact, body, traverse, geometry, friction and
  winder-section modules are replaced by empty stand-ins before the package is
  imported (every name the package re-exports from them is an inert
  placeholder; no section is registered), so it runs without any contact code;
- ``present``: the winder sections are imported and registered (contact laws,
  bodies, traverse geometry loaded), the scene declares none of them;
- ``declared-idle`` (for information): the scene declares an ``[eyelet]`` on
  the filament line whose 1 mm bore the 10 um pluck never touches, so the
  contact component is assembled and searched every evaluation but never
  acts.

Per process: the median over 7 blocks of 100 ``system.force`` calls, and the
median over 7 runs of a 2 ms fixed-step generalised-alpha simulation (time
per step). Configurations alternate (absent, present, idle, absent, ...) over
``--repeats`` rounds so slow drifts of the shared machine hit all alike; the
summary reports medians over rounds and the ratios present / absent.

Output: ``DIR/components.csv`` (one row per process) and
``DIR/components_summary.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

import pandas as pd

from filwind._io import write_json, write_table

__all__ = ["configure", "run", "CONFIGS", "CONTACT_MODULES"]

#: modules that make up the contact code
CONTACT_MODULES = ("simulator._winder_sections", "simulator._bodies", "simulator._contact",
                   "simulator._traverse", "simulator._geometry", "simulator._friction")
CONFIGS = ("absent", "present", "declared-idle")

_WORKER = r"""
import json, statistics, sys, time
config = sys.argv[1]
blocked = {blocked!r}
if config == "absent":
    import types
    for name in blocked:  # stand-ins: any name imported from them is an inert placeholder
        stub = types.ModuleType(name)
        def placeholder(attr):
            if attr.startswith("__"):
                raise AttributeError(attr)
            return object()
        stub.__getattr__ = placeholder
        sys.modules[name] = stub
import numpy as np
import simulator
from simulator._bench_work_precision import filament_scene
from simulator._scene import build_model, parse_scene
from simulator import IntegratorOptions, simulate
if config != "absent":
    import simulator._winder_sections  # registers [traverse], [eyelet], ... and loads contact code
raw = filament_scene(n_elements=22, t_end_s=2e-3, output_dt_s=2.5e-4)
if config == "declared-idle":
    raw["eyelet"] = {{"centre_m": [0.1, 0.0, 0.0], "bore_radius_m": 1.0e-3,
                      "contact": {{"stiffness": 2.0e7, "mu": 0.3}}}}
model = build_model(parse_scene(raw))
q, v = model.initial_state()
blocks = []
for _ in range(7):
    t0 = time.perf_counter()
    for _ in range(100):
        model.force(0.0, q, v)
    blocks.append((time.perf_counter() - t0) / 100)
steps = []
opts = IntegratorOptions(step_s=2e-5, fixed_step=True)
for _ in range(7):
    res = simulate(model, t_end_s=2e-3, output_dt_s=2.5e-4, integrator="generalized-alpha",
                   options=opts, energy=False)
    assert res.success, res.message
    steps.append(res.wall_s / res.steps)
loaded = sorted(m for m in blocked
                if isinstance(getattr(sys.modules.get(m), "__file__", None), str))
print(json.dumps({{"force_us": 1e6 * statistics.median(blocks),
                  "step_us": 1e6 * statistics.median(steps),
                  "components": [c.name for c in model.components], "contact_modules_loaded": loaded}}))
"""


def _measure(config: str) -> dict:
    code = _WORKER.format(blocked=list(CONTACT_MODULES))
    out = subprocess.run([sys.executable, "-c", code, config], capture_output=True, text=True,
                         check=False)
    if out.returncode != 0:
        return {"config": config, "error": out.stderr.strip().splitlines()[-1:]}
    return {"config": config, **json.loads(out.stdout.strip().splitlines()[-1])}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--repeats", type=int, default=5, help="rounds over the configurations")
    parser.add_argument("--quick", action="store_true", help="two rounds")


def run(args: argparse.Namespace) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for k in range(2 if args.quick else args.repeats):
        for config in CONFIGS:
            row = {"round": k, **_measure(config)}
            rows.append(row)
            print(row, flush=True)
    df = pd.DataFrame(rows)
    df["components"] = df.get("components", pd.Series(dtype=object)).astype(str)
    df["contact_modules_loaded"] = df.get("contact_modules_loaded",
                                          pd.Series(dtype=object)).astype(str)
    write_table(df, args.out / "components.csv", fmt="csv")
    ok = df[df.get("force_us").notna()] if "force_us" in df else df.iloc[0:0]
    summary = {"repeats": int(df["round"].nunique()), "configs": {}}
    for config, g in ok.groupby("config"):
        summary["configs"][config] = {"force_us": statistics.median(g["force_us"]),
                                      "step_us": statistics.median(g["step_us"]),
                                      "processes": len(g)}
    c = summary["configs"]
    if "absent" in c and "present" in c:
        summary["present_over_absent_force"] = c["present"]["force_us"] / c["absent"]["force_us"]
        summary["present_over_absent_step"] = c["present"]["step_us"] / c["absent"]["step_us"]
    write_json(summary, args.out / "components_summary.json")
    print(json.dumps(summary, indent=1))
    return 0 if "present_over_absent_step" in summary else 1
