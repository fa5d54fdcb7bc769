"""``filwind paper --out DIR``: the seed paper's reversing case, figures and comparison.

Runs ``data_samples/scenes/paper_reversing.toml`` (or ``--scene``; ``--quick``
for the quick variant) into ``DIR/run`` and writes, in ``DIR``:

- ``fig10_shape.png``: filament shape at t = 0.0045, 0.0078, 0.0101, 0.0119 s
  (front view x-z and side view y-z; instants beyond the run are skipped, and a
  run shorter than 4.5 ms shows four instants spread over it);
- ``fig11_nodes.png``: displacements of Node 1 and Node 3 (x, y, z);
- ``fig12a_tension.png``: tension at Node 10 (the paper's node) and at the
  node nearest the traverse plane;
- ``fig12b_vane_force.png``: contact force of every vane;
- ``comparison.csv`` / ``comparison.md``: our numbers beside the paper's, each
  difference explained;
- unless ``--no-sweep``: ``sweep.csv``, ``sweep.md`` and ``sweep.png``: the
  no-contact time at the reversal and the tension fluctuation against the
  handover offset (and the equivalent rotor-B phase error), from runs of the
  main scene (or ``--sweep-scene``) with ``traverse.handover_offset_s`` set to
  each of ``--offsets`` (into ``DIR/sweep/<offset>``).

Exit 0 when every run finished, 1 if one failed (its partial outputs are
still written and analysed), 2 on bad input.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["configure", "run", "PAPER", "paper_comparison", "reversal_metrics", "write_figures"]

_SCENES = Path(__file__).resolve().parent.parent / "data_samples" / "scenes"
#: the paper's reported numbers (seed text) and the instants of its Figure 10
PAPER = {"startup_peak_N": 1.4, "plateau_N": 0.2, "gap_s": 2.1e-4, "max_vane_force_N": 1.5,
         "transport_mm": 754.0, "traverse_mm": 60.7}
FIG10_TIMES = (0.0045, 0.0078, 0.0101, 0.0119)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--scene", default=None, help="scene (default data_samples/scenes/paper_reversing.toml)")
    parser.add_argument("--quick", action="store_true", help="use paper_reversing_quick.toml as the main run")
    parser.add_argument("--no-sweep", action="store_true", help="skip the handover-offset sweep")
    parser.add_argument("--sweep-scene", default=None, help="scene for the sweep (default: the main scene)")
    parser.add_argument("--offsets", default="-4.2e-4,-2.1e-4,-1e-4,0,5e-5,1e-4,2.1e-4,4.2e-4",
                        help="handover offsets [s], comma separated (negative: the arriving vane is early)")


def _load(path):
    from ._scene import load_scene
    return load_scene(path)


def _run_scene(scene, out: Path):
    from ._outputs import write_outputs
    from ._scene import simulate_scene

    sr = simulate_scene(scene)
    write_outputs(out, sr.model, sr.result, sr.scene.resolved, recorder=sr.recorder)
    return sr


def _node_near_plane(summary: dict) -> int:
    """1-based node nearest the traverse plane (the paper's Node 10 in its mesh)."""
    sc = summary["scene"]
    z0, z1 = sc["filament"]["start_m"][2], sc["filament"]["end_m"][2]
    n = sc["filament"]["n_elements"]
    z = np.linspace(z0, z1, n + 1)
    return int(np.argmin(np.abs(z - sc["traverse"]["plane_z_m"]))) + 1


def _nodal_tension(run_dir: Path, node: int, summary: dict) -> pd.DataFrame:
    ten = pd.read_parquet(run_dir / "tension.parquet")
    l = summary["model"]["element_length_m"]
    s = (node - 1) * l
    sub = ten[np.isclose(ten["s_m"], s, atol=1e-9 * max(l, 1.0))]
    if sub.empty:   # no nodal stations written: use the nearest element midpoints
        sub = ten[np.isclose(ten["s_m"], s + 0.5 * l)]
    return sub.groupby("t_s", as_index=False)["tension_N"].mean()


def reversal_metrics(run_dir: str | Path) -> dict:
    """Reversal numbers of one run folder.

    Returns ``gap_s`` (no-contact time of the traverse at the first A -> B
    handover in the contact record, 0 if it has no gap, nan if none),
    ``t_handover_s`` (its start),
    ``tension_fluctuation_N`` (max - min of the tension at the node nearest the
    traverse plane within [-0.5, +1.0] ms of the kinematic reversal),
    ``max_vane_force_N``, ``t_reversal_s`` (release of the departing vane by
    kinematics), ``node``.
    """
    from ._winder_sections import _traverse_geometry

    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    tr = summary["scene"]["traverse"]
    g = _traverse_geometry(tr)
    t_end = summary["t_last_s"] or 0.0
    release = g.reach_times(t_end, "A")
    arrive = g.reach_times(t_end, "B")
    t_rev = float(min(release[0], arrive[0])) if release.size and arrive.size else math.nan
    node = _node_near_plane(summary)
    ten = _nodal_tension(run_dir, node, summary)
    # the first handover A -> B seen in the contact record (it may precede the kinematic
    # reversal when the filament flies ahead of vane A and meets the arriving vane early)
    revs = [r for r in summary.get("reversals", []) if r["from"] == "A" and r["to"] == "B"]
    gap = revs[0]["gap_s"] if revs else math.nan
    t_handover = revs[0]["time_s"] if revs else math.nan
    win = ten[(ten["t_s"] >= t_rev - 5e-4) & (ten["t_s"] <= t_rev + 1e-3)] if math.isfinite(t_rev) else ten[:0]
    fluct = float(win["tension_N"].max() - win["tension_N"].min()) if len(win) else math.nan
    return {"gap_s": gap, "tension_fluctuation_N": fluct, "t_reversal_s": t_rev, "t_handover_s": t_handover,
            "node": node,
            "max_vane_force_N": summary.get("max_vane_contact_force_N", math.nan),
            "status": summary["status"]}


def _paper_node(summary: dict) -> int:
    """Node 10 of the paper's numbering (the last node if the mesh is shorter)."""
    return min(10, summary["scene"]["filament"]["n_elements"] + 1)


def paper_comparison(run_dir: str | Path) -> pd.DataFrame:
    """Our numbers beside the paper's, with the physical explanation of each difference.

    Tensions are those of Node 10 (the paper's node; in our mesh the span above
    the traverse, whose tension is uniform there), the no-contact time is the
    first A -> B handover gap of the contact record.
    """
    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    sc = summary["scene"]
    node = _paper_node(summary)
    ten = _nodal_tension(run_dir, node, summary)
    t_last = summary["t_last_s"] or 0.0
    ramp = sc["transport"]["ramp_s"]
    nip = float(_nodal_tension(run_dir, 1, summary)["tension_N"].mean())
    early = ten[ten["t_s"] <= max(1e-3, 3 * ramp)]
    late = ten[ten["t_s"] >= min(2e-3, 0.5 * t_last)]
    rev = reversal_metrics(run_dir)
    v = abs(sc["transport"]["speed_m_s"])
    tr = sc["traverse"]
    vt = tr["traverse_speed_m_s"]
    rho_a, ea = sc["filament"]["linear_density_kg_m"], sc["filament"]["axial_stiffness_N"]
    step = v * math.sqrt(ea * rho_a)          # v A sqrt(E rho) = v sqrt(EA rhoA)
    T = sc["tension"]["force_N"]
    a = tr["plane_z_m"] - sc["filament"]["start_m"][2]
    b = sc["eyelet"]["centre_m"][2] - tr["plane_z_m"] if sc.get("eyelet") else math.inf
    half = tr["stroke_m"] / 2
    push = T * (vt / v + half / b)
    start = (f"our line runs at speed from t = 0 (ramp {ramp:.2g} s): an abrupt start gives the axial wave "
             f"dT = v sqrt(EA rhoA) = {step:.3g} N (physics.md §3.3; 1.40 N at E = 2 GPa, the paper's peak), "
             "which the force-controlled supply end reflects as compression below rhoA v^2: the moving span "
             "turns supercritical and buckles, so we start in the running state and the peak is that of the "
             "vane engagement" if ramp == 0 else
             f"a velocity-step artefact: an instantaneous start gives dT = v sqrt(EA rhoA) = {step:.3g} N "
             f"(physics.md §3.3); our line speed ramps over {ramp:.2g} s, so the peak depends on the ramp")
    rows = [
        ("start-up tension peak [N]", PAPER["startup_peak_N"], float(early["tension_N"].max()) if len(early)
         else math.nan, start),
        ("plateau tension [N]", PAPER["plateau_N"], float(late["tension_N"].median()) if len(late) else math.nan,
         f"our Node {node} carries the {T} N applied at the supply end (uniform in the steady moving span; "
         f"friction at eyelet, vanes and slot adds a little toward the package: {nip:.3g} N mean at Node 1). "
         "The paper's 0.2 N is "
         f"near T - rhoA v^2 = {T - rho_a * v * v:.3g} N, the effective tension of the moving span, i.e. its "
         "'static equivalent' load is not the material tension"),
        ("no-contact time at reversing [s]", PAPER["gap_s"], rev["gap_s"],
         f"released at N, the filament relaxes toward the line to the lay point, which trails by v_t a/v = "
         f"{vt * a / v * 1e3:.2g} mm over our free length a = {a * 1e3:.3g} mm; the returning vane catches it "
         f"within a/v = {a / v * 1e3:.2g} ms; shorter when it arrives early (down to a pinch), longer when "
         f"late: see the sweep (handover offset {tr['handover_offset_s']:.2g} s here); the paper's 0.21 ms "
         "needs a ~10 mm free length; not measurable from one 4000 Hz reversal"),
        ("maximum vane contact force [N]", PAPER["max_vane_force_N"], rev["max_vane_force_N"],
         f"the quasi-static push is only T (v_t/v + x/b) <= {push:.2g} N (b = {b:.3g} m apex height); every "
         "peak above it is an impact (the vane engaging at t = 0, the arriving vane at the reversal), of order "
         "K^(1/(n+1)) (m v^2)^(n/(n+1)) for the law K delta^n and the element mass m: mesh- and law-dependent "
         "(physics.md §3.3); our soft bundle law gives lower peaks than a solid-PET Hertz law, and output "
         "sampling under-resolves impacts shorter than output_dt_s"),
        ("transport distance [mm]", PAPER["transport_mm"], v * t_last * 1e3,
         "kinematics: line speed x simulated time"),
        ("traverse distance [mm]", PAPER["traverse_mm"], vt * max(t_last - tr["ramp_s"] / 2, 0.0) * 1e3,
         "kinematics: mean traverse speed x time on the rotor clock (the rotor ramp costs half its length)"),
    ]
    return pd.DataFrame(rows, columns=["quantity", "paper", "filwind", "explanation"])


def _shape_instants(times: np.ndarray) -> np.ndarray:
    """Output instants nearest the paper's Figure-10 times; for a run shorter than the first,
    four instants spread over the run (its 20, 40, 60 and 80 %)."""
    inside = [t for t in FIG10_TIMES if t <= times[-1] + 1e-12]
    wanted = inside or list(np.linspace(0.2, 0.8, 4) * times[-1])
    return np.unique([times[np.argmin(np.abs(times - t))] for t in wanted])


def write_figures(run_dir: str | Path, out: str | Path) -> list[Path]:
    """Figures 10, 11, 12a, 12b of the paper from one run folder."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from filwind._io import atomic_path

    run_dir, out = Path(run_dir), Path(out)
    summary = json.loads((run_dir / "summary.json").read_text())
    nodes = pd.read_parquet(run_dir / "nodes.parquet")
    contacts = pd.read_parquet(run_dir / "contacts.parquet")
    times = np.unique(nodes["t_s"].to_numpy())
    written = []

    def save(fig, name):
        path = out / name
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
        plt.close(fig)
        written.append(path)

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(8, 4.5), sharey=True)
    for ti in _shape_instants(times):
        snap = nodes[nodes["t_s"] == ti].sort_values("node")
        ax1.plot(snap["x_m"] * 1e3, snap["z_m"] * 1e3, ".-", label=f"t = {ti:.4f} s")
        ax2.plot(snap["y_m"] * 1e3, snap["z_m"] * 1e3, ".-")
    ax1.axhline(summary["scene"]["traverse"]["plane_z_m"] * 1e3, color="0.7", lw=0.8, ls="--")
    ax1.set_xlabel("x (traverse) [mm]")
    ax1.set_ylabel("z [mm]")
    ax2.set_xlabel("y [mm]")
    ax1.legend(fontsize=7)
    fig.suptitle("Filament shape (cf. paper Fig. 10)")
    save(fig, "fig10_shape.png")

    fig, axes = plt.subplots(3, 1, figsize=(6, 6), sharex=True)
    for node in (1, 3):
        sub = nodes[nodes["node"] == node].sort_values("t_s")
        for ax, c in zip(axes, ("x_m", "y_m", "z_m")):
            ax.plot(sub["t_s"], (sub[c] - sub[c].iloc[0]) * 1e3, label=f"Node {node}")
            ax.set_ylabel(f"Δ{c[0]} [mm]")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Node displacements (cf. paper Fig. 11)")
    save(fig, "fig11_nodes.png")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for node, what in ((_paper_node(summary), "span above the traverse"),
                       (_node_near_plane(summary), "at the traverse")):
        ten = _nodal_tension(run_dir, node, summary)
        ax.plot(ten["t_s"], ten["tension_N"], lw=0.8, label=f"Node {node} ({what})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tension [N]")
    ax.legend(fontsize=7)
    ax.set_title("Filament tension (cf. paper Fig. 12a, Node 10)")
    fig.tight_layout()
    save(fig, "fig12a_tension.png")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for body, g in contacts[contacts["body"].astype(str).str.startswith("vane_")].groupby("body"):
        if g["normal_N"].max() > 0:
            ax.plot(g["t_s"], g["normal_N"], lw=0.8, label=str(body))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("vane contact force [N]")
    ax.set_title("Vane contact force (cf. paper Fig. 12b)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, "fig12b_vane_force.png")
    return written


def _markdown(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |")
    return "\n".join(lines) + "\n"


def _write_text(path: Path, text: str) -> None:
    from filwind._io import atomic_path
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _sweep(scene_path, offsets, out: Path) -> tuple[pd.DataFrame, bool]:
    from ._scene import parse_scene
    from filwind._schema import load_toml

    raw = load_toml(scene_path)
    rows, ok = [], True
    for off in offsets:
        r = copy.deepcopy(raw)
        r["traverse"]["handover_offset_s"] = float(off)
        scene = parse_scene(r, file=scene_path)
        folder = out / f"offset_{off:+.2e}"
        sr = _run_scene(scene, folder)
        ok &= sr.result.status == "finished"
        m = reversal_metrics(folder)
        omega = sr.scene.resolved["traverse"]["rotor_speed_rpm"] * 2 * math.pi / 60
        rows.append({"handover_offset_s": float(off), "rotor_b_phase_error_deg": math.degrees(omega * off),
                     "no_contact_s": m["gap_s"], "t_handover_s": m["t_handover_s"],
                     "t_reversal_kinematic_s": m["t_reversal_s"],
                     "tension_fluctuation_N": m["tension_fluctuation_N"],
                     "max_vane_force_N": m["max_vane_force_N"], "status": m["status"]})
    return pd.DataFrame(rows), ok


def _plot_sweep(df: pd.DataFrame, path: Path) -> None:
    """No-contact time (top) and tension fluctuation and peak vane force (bottom, log scale)
    against the handover offset."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from filwind._io import atomic_path

    off = df["handover_offset_s"] * 1e3
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 5.5), sharex=True)
    ax1.plot(off, df["no_contact_s"] * 1e3, "o-", label="no-contact time (0: pinch or knock)")
    ax1.set_ylabel("no-contact time [ms]")
    ax2.semilogy(off, df["tension_fluctuation_N"], "s-", label="tension fluctuation (max - min)")
    ax2.semilogy(off, df["max_vane_force_N"], "^-", label="max vane force")
    ax2.set_ylabel("[N]")
    for ax in (ax1, ax2):
        ax.axvline(-0.21, color="0.6", ls="--", lw=0.8, label="paper: arrive 0.21 ms early")
        ax.legend(fontsize=7)
    ax2.set_xlabel("handover offset [ms] (arriving vane late > 0, timed at the filament)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from filwind._errors import UserError

    out = Path(args.out)
    try:
        offsets = [float(x) for x in args.offsets.split(",") if x.strip()]
    except ValueError as err:
        raise UserError("must be comma-separated numbers [s]", field="--offsets", value=args.offsets) from err
    main_scene = args.scene or str(_SCENES / ("paper_reversing_quick.toml" if args.quick else "paper_reversing.toml"))
    sr = _run_scene(_load(main_scene), out / "run")
    ok = sr.result.status == "finished"
    write_figures(out / "run", out)
    table = paper_comparison(out / "run")
    from filwind._io import write_table
    write_table(table, out / "comparison", fmt="csv")
    _write_text(out / "comparison.md", _markdown(table))
    print(_markdown(table[["quantity", "paper", "filwind"]]))
    if not args.no_sweep:
        sweep_scene = args.sweep_scene or main_scene
        df, ok_sweep = _sweep(sweep_scene, offsets, out / "sweep")
        ok &= ok_sweep
        write_table(df, out / "sweep", fmt="csv")
        _write_text(out / "sweep.md", _markdown(df))
        _plot_sweep(df, out / "sweep.png")
        print(_markdown(df))
    return 0 if ok else 1
