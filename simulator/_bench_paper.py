"""``filwind bench paper --out DIR``: the paper scene, wall time and Node-10 tension error.

Runs a reversing scene (default ``data_samples/scenes/paper_reversing.toml``;
``--quick`` for the quick variant) as given, and a reference of the same scene
refined ``--refine`` times in time: ``max_step_s / refine`` and tolerances
``/ refine^2`` (generalised-alpha is second order, so this shrinks the steps
about ``refine``-fold). The error is the RMS over the output instants of the
tension at Node 10 (the paper's numbering; mid-span of the traverse triangle
in our 45 mm mesh) and, separately, at the node nearest the traverse plane,
relative to the RMS of the reference tension there. The target of issue 3 is
1 % at Node 10 in at most 10 s for the 14.2 ms scene on a 2-core machine. A
10 us warm-up run compiles the numba kernels first; its wall time is reported
(``warmup_wall_s``) but not counted.

A mesh-refined reference (4x the elements) is not run: with contact at every
element the refined run takes hours on a 2-core machine; the vane impact
peak is mesh-dependent by construction (physics.md §3.3), so a mesh
reference would measure the model, not the integrator.

Output: ``DIR/paper_bench.csv`` (one row per run: ``run, wall_s, steps,
rejected_steps, newton_iterations, status, rms_error_rel_node10,
rms_error_rel_traverse``) and ``DIR/paper_bench.json`` (the same plus the
scene, the nodes and the warm-up time).
"""

from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["configure", "run"]

_SCENES = Path(__file__).resolve().parent.parent / "data_samples" / "scenes"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--quick", action="store_true", help="use paper_reversing_quick.toml")
    parser.add_argument("--scene", default=None, help="another reversing scene")
    parser.add_argument("--refine", type=float, default=4.0, help="time refinement of the reference")
    parser.add_argument("--t-end", type=float, default=None, help="simulate only up to this time [s]")


def _tension_at(model, result, node: int) -> np.ndarray:
    out = []
    xi = (0.0,) if node <= model.n_elements else (1.0,)
    el = min(node - 1, model.n_elements - 1)
    for t, q, v in zip(result.t_s, result.q, result.v):
        out.append(model.tension(float(t), q, v, xi)[el, 0])
    return np.asarray(out)


def _rms_rel(y: np.ndarray, ref: np.ndarray) -> float:
    n = min(len(y), len(ref))
    return math.sqrt(np.mean((y[:n] - ref[:n]) ** 2)) / math.sqrt(np.mean(ref[:n] ** 2))


def run(args: argparse.Namespace) -> int:
    from filwind._errors import UserError
    from filwind._io import write_json, write_table
    from filwind._schema import load_toml

    from ._scene import parse_scene, simulate_scene

    if not args.refine > 1:
        raise UserError("must exceed 1", field="--refine", value=args.refine)
    path = args.scene or str(_SCENES / ("paper_reversing_quick.toml" if args.quick else "paper_reversing.toml"))
    raw = load_toml(path)
    if "traverse" not in raw:
        raise UserError("not a reversing scene: no [traverse] section", file=path, field="traverse")
    if args.t_end is not None:
        raw["scene"]["t_end_s"] = float(args.t_end)
    ref = copy.deepcopy(raw)
    integ = ref.setdefault("integrator", {})
    integ["rtol"] = integ.get("rtol", 1e-6) / args.refine ** 2
    integ["atol"] = integ.get("atol", 1e-9) / args.refine ** 2
    integ["max_step_s"] = integ.get("max_step_s", raw["scene"]["output_dt_s"]) / args.refine
    # warm-up: compile the numba kernels on a 10 us run, so the timed runs exclude compilation
    warm = copy.deepcopy(raw)
    warm["scene"]["t_end_s"] = min(1e-5, raw["scene"]["t_end_s"])
    warmup_s = simulate_scene(parse_scene(warm, file=path)).result.wall_s
    rows, series, nodes = [], {}, None
    for name, r in (("scene", raw), (f"reference_x{args.refine:g}", ref)):
        scene = parse_scene(r, file=path)
        sr = simulate_scene(scene)
        if nodes is None:
            fil = scene.resolved["filament"]
            z = np.linspace(fil["start_m"][2], fil["end_m"][2], fil["n_elements"] + 1)
            traverse = int(np.argmin(np.abs(z - scene.resolved["traverse"]["plane_z_m"]))) + 1
            nodes = {"node10": min(10, fil["n_elements"] + 1), "traverse": traverse}
        res = sr.result
        series[name] = {k: _tension_at(sr.model, res, n) for k, n in nodes.items()}
        rows.append({"run": name, "wall_s": res.wall_s, "steps": res.steps, "rejected_steps": res.rejected_steps,
                     "newton_iterations": res.newton_iterations, "status": res.status})
        print(f"{name}: {res.status}, {res.steps} steps, {res.wall_s:.3g} s wall")
    for k in nodes:
        rows[0][f"rms_error_rel_{k}"] = _rms_rel(series["scene"][k], series[rows[1]["run"]][k])
        rows[1][f"rms_error_rel_{k}"] = 0.0
    err = rows[0]["rms_error_rel_node10"]
    args.out.mkdir(parents=True, exist_ok=True)
    write_table(pd.DataFrame(rows), args.out / "paper_bench", fmt="csv")
    write_json({"scene": path, "t_end_s": raw["scene"]["t_end_s"], "nodes": nodes, "refine": args.refine,
                "warmup_wall_s": warmup_s, "runs": rows, "tension_rms_error_rel": err},
               args.out / "paper_bench.json")
    print(f"Node {nodes['node10']} tension RMS error {100 * err:.3g} % of the reference "
          f"(Node {nodes['traverse']} at the traverse: {100 * rows[0]['rms_error_rel_traverse']:.3g} %); "
          f"wall {rows[0]['wall_s']:.3g} s (reference {rows[1]['wall_s']:.3g} s; compile warm-up "
          f"{warmup_s:.3g} s not counted)")
    return 0 if all(r["status"] == "finished" for r in rows) else 1
