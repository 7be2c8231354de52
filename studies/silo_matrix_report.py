"""Tables and figures of docs/silo/matrix/ from the CSVs studies/silo_matrix.py wrote.

    PYTHONPATH=. .venv/bin/python studies/silo_matrix_report.py [--extract]

Reads ``<docs>/matrix_<group>.csv`` (default docs/silo/matrix/) and writes:

- the README's generated blocks, between ``<!-- begin:NAME -->`` and ``<!-- end:NAME -->``
  (text outside them is kept; a missing README gets a skeleton with every block);
- robustness.png, beverloo.png, hopper.png, height.png, sandglass.png.

``--extract`` first reads the run folders (``--runs``, default results/silo_matrix/, which
git ignores) of every label in those CSVs and writes two more CSVs beside them, which the
tables then use: ``stages.csv`` (one row per continuation stage: eps_hat, the position on
the orifice-opening load path, converged, Newton iterations, SNES reason) and
``runs_extra.csv`` (per run: the whole process's time, the 1-minute load before / mean /
max / after, the opening path's stages, failures and iterations, the load reached, the
regularization's remaining error estimate). Without ``--extract`` they are read as they are.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
from pathlib import Path

import numpy as np

from studies.silo_before import per_eps_table, write_csv
from studies.silo_fits import beverloo_fit, pure_power_law_exponent, shifted_power_law_fit

ROOT = Path(__file__).resolve().parents[1]
GROUPS = ("robustness", "beverloo", "hopper", "height", "sandglass")

# cases/silo_flat.yaml and cases/hopper.yaml
D_GRAIN, RHO_P, PHI_MAX, G = 1.0e-3, 2500.0, 0.6, 9.81
RHO_B = RHO_P * PHI_MAX
# cases/sandglass.yaml, Basilisk's units
SG_D, SG_RHO_P, SG_G = 1.0 / 30.0, 1.0 / 0.6, 1.0
SG_MESHES = (("case", "case (0.1 / 0.025)"), ("fine", "fine (0.0707 / 0.0177)"),
             ("finest", "finest (0.05 / 0.0125)"))
BASILISK_L7_S = 33.1          # docs/silo/sandglass/README.md, one orifice, LEVEL 7 wall time
BASILISK_L8_S = 253.9
SESSION3 = {"C": 1.321, "k": 1.31, "n": 1.634, "k_free": -0.05, "n_volume": 1.594,
            "widths": "12, 15, 18, 20, 25"}
MATRIX_KEYS = ("mass_flow_rate", "cost_in_linear_solves", "wall_time_s",
               "outflow_solid_fraction", "outlet_integral", "final_eps_hat", "load_mean",
               "basilisk_Q_published")


# --------------------------------------------------------------------------- reading

def _number(value: str):
    if value in ("", None):
        return None
    try:
        return int(value)
    except ValueError:
        try:
            return float(value)
        except ValueError:
            return value


def read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as stream:
        return [{k: _number(v) for k, v in r.items()} for r in csv.DictReader(stream)]


def extract(runs: Path, docs: Path, labels: list[str]) -> None:
    """stages.csv and runs_extra.csv from the run folders (module docstring)."""
    stage_rows, extra = [], []
    for label in labels:
        out = runs / label
        path = out / "summary.json"
        if not path.exists():
            path = out / "failed" / "summary.json"
        if not path.exists() or not (out / "study_run.json").exists():
            continue
        summary = json.loads(path.read_text())
        run = json.loads((out / "study_run.json").read_text())
        stages = summary.get("newton", {}).get("stages", [])
        for st in stages:
            stage_rows.append({"label": label, "stage": st["stage"], "eps_hat": st["eps_hat"],
                               "load": st["load"], "converged": st["converged"],
                               "iterations": st["iterations"], "reason": st["reason"]})
        opening = [st for st in stages if st["load"] is not None]
        walk = [st for st in stages if st["load"] is None]
        reached = [st["load"] for st in opening if st["converged"]]
        extra.append({
            "label": label, "process_time_s": run["process_time_s"],
            "load_before": round(run["load_before"], 2), "load_mean": run["load_mean"],
            "load_max": round(run["load_max"], 2), "load_after": round(run["load_after"], 2),
            "finished": run["finished"],
            "opening_stages": len(opening),
            "opening_failed_stages": sum(not st["converged"] for st in opening),
            "opening_iterations": sum(st["iterations"] for st in opening),
            "opening_load_reached": max(reached) if reached else None,
            "walk_stages": len(walk),
            "walk_failed_stages": sum(not st["converged"] for st in walk),
            "walk_iterations": sum(st["iterations"] for st in walk),
            "regularization_error_estimate":
                summary.get("regularization", {}).get("remaining_error_estimate"),
            "linear_solve_time_s": summary.get("linear_solve_time_s"),
        })
    write_csv(docs / "stages.csv", stage_rows)
    write_csv(docs / "runs_extra.csv", extra)


def load_all(docs: Path) -> tuple[dict[str, list[dict]], dict[str, dict]]:
    groups = {g: read_csv(docs / f"matrix_{g}.csv") for g in GROUPS}
    extra = {r["label"]: r for r in read_csv(docs / "runs_extra.csv")}
    for rows in groups.values():
        for r in rows:
            r.update({k: v for k, v in extra.get(r["label"], {}).items()
                      if k not in ("label", "load_mean")})
            r["converged"] = r["status"] == "converged"
    return groups, extra


# --------------------------------------------------------------------------- formatting

def fmt(value, spec: str = "") -> str:
    if value is None or value == "" or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(value, spec) if spec else str(value)


def eps(value) -> str:
    return "-" if value is None else f"{value:.2g}"


def pct(value) -> str:
    return "-" if value is None else f"{value:+.2%}"


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *["| " + " | ".join(r) + " |" for r in rows]]


def overrides(r: dict) -> dict:
    return json.loads(r["overrides"])


def short_reason(reason) -> str:
    return "" if not reason else str(reason)


def load_text(rows: list[dict]) -> str:
    means = [r["load_mean"] for r in rows if r.get("load_mean") is not None]
    highs = [r["load_max"] for r in rows if r.get("load_max") is not None]
    if not means:
        return "-"
    text = f"1-minute load mean {min(means):.1f} ... {max(means):.1f}"
    return text + (f", max {max(highs):.1f}" if highs else "")


def time_text(rows: list[dict]) -> str:
    total = sum(r.get("process_time_s") or r["wall_time_s"] or 0.0 for r in rows)
    return f"{total / 60:.1f} min"


# --------------------------------------------------------------------------- robustness

def robustness_label(r: dict) -> tuple[int, str, float]:
    m = re.match(r"robust_D(\d+)d_(\w+)_s(\d+)", r["label"])
    return int(m.group(1)), m.group(2), float(overrides(r)["top.surcharge"])


def robustness_blocks(rows: list[dict]) -> dict[str, list[str]]:
    body = []
    for r in rows:
        n, walls, surcharge = robustness_label(r)
        body.append([f"{n}", "Coulomb 25 deg" if walls == "coulomb" else "no-slip",
                     f"{surcharge / (RHO_P * G * D_GRAIN):.0f}",
                     "yes" if r["converged"] else "**no**", fmt(r["attempts"]),
                     fmt(r["newton_iterations"]),
                     f"{fmt(r.get('opening_iterations'))} ({fmt(r.get('opening_stages'))}"
                     f" / {fmt(r.get('opening_failed_stages'))})",
                     f"{fmt(r.get('walk_iterations'))} ({fmt(r.get('walk_stages'))})",
                     fmt(r["cost_in_linear_solves"], ".0f"), eps(r["final_eps_hat"]),
                     fmt(r["mass_flow_rate"], ".4f"), fmt(r["dofs"]),
                     fmt(r.get("process_time_s"), ".1f"), fmt(r["load_mean"], ".1f")])
    header = ["D [d]", "walls and floor", "surcharge [rho_p g d]", "converged", "attempts",
              "Newton its", "opening its (stages / failed)", "eps walk its (stages)",
              "cost [solves]", "final eps_hat", "rate [kg/(m s)]", "dofs", "time [s]",
              "load"]
    failed = [r for r in rows if not r["converged"]]
    conv = [r for r in rows if r["converged"]]
    costs = [r["cost_in_linear_solves"] for r in conv]
    its = [r["newton_iterations"] for r in conv]
    share = [r["opening_iterations"] / r["newton_iterations"] for r in conv
             if r.get("opening_iterations") is not None]
    summary = [
        f"- converged: **{len(conv)} / {len(rows)}**; attempts = 1 in "
        f"{sum(r['attempts'] == 1 for r in rows)} / {len(rows)} runs (failed runs included);",
        f"- Newton iterations of the converged runs: {min(its)} ... {max(its)} "
        f"(median {np.median(its):.0f}); cost_in_linear_solves {min(costs):.0f} ... "
        f"{max(costs):.0f} (median {np.median(costs):.0f});",
    ]
    if share:
        summary.append("- the orifice-opening load path (the stages with a `load` in "
                       f"summary.json, all at eps_hat 0.1) takes {min(share):.0%} ... "
                       f"{max(share):.0%} of a converged run's Newton iterations (median "
                       f"{np.median(share):.0%}); the eps walk "
                       f"after it, {min(r['walk_iterations'] for r in conv)} ... "
                       f"{max(r['walk_iterations'] for r in conv)} iterations;")
    summary.append("- final eps_hat: " + ", ".join(
        f"{eps(e)} in {sum(r['final_eps_hat'] == e for r in conv)}"
        for e in sorted({r['final_eps_hat'] for r in conv})) + " converged runs;")
    summary.append(f"- {len(rows)} runs, {time_text(rows)} in all, {load_text(rows)}.")
    fail = table(["run", "reason (summary.json)", "opening load reached",
                  "opening stages (failed)", "Newton its", "time [s]"],
                 [[r["label"], short_reason(r["reason"]), fmt(r.get("opening_load_reached"), ".4g"),
                   f"{fmt(r.get('opening_stages'))} ({fmt(r.get('opening_failed_stages'))})",
                   fmt(r["newton_iterations"]), fmt(r.get("process_time_s"), ".1f")]
                  for r in failed]) if failed else ["none"]
    return {"robustness": table(header, body), "robustness_summary": summary,
            "robustness_failures": fail}


def robustness_figure(rows: list[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    styles = {("coulomb", 0): ("C0", "o", "Coulomb, surcharge 0"),
              ("coulomb", 2): ("C0", "s", "Coulomb, surcharge 2 rho_p g d"),
              ("noslip", 0): ("C3", "o", "no-slip, surcharge 0"),
              ("noslip", 2): ("C3", "s", "no-slip, surcharge 2 rho_p g d")}
    for (walls, s), (colour, marker, name) in styles.items():
        mine = [r for r in rows if robustness_label(r)[1] == walls
                and round(robustness_label(r)[2] / (RHO_P * G * D_GRAIN)) == s]
        for ax, key in zip(axes, ("newton_iterations", "opening_iterations")):
            ok = [r for r in mine if r["converged"]]
            bad = [r for r in mine if not r["converged"]]
            ax.plot([robustness_label(r)[0] for r in ok], [r[key] for r in ok], marker=marker,
                    color=colour, ls="-" if s == 0 else "--", mfc="none" if s else colour,
                    label=name)
            if bad:
                ax.plot([robustness_label(r)[0] for r in bad], [r[key] for r in bad], "x",
                        color=colour, ms=10, mew=2)
    axes[0].set_title("Newton iterations, whole run (x: failed)")
    axes[1].set_title("of which on the orifice-opening load path")
    for ax in axes:
        ax.set_xlabel("orifice width D [grain diameters d]")
        ax.set_ylabel("Newton iterations")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Robustness matrix: flat silo W = 100 d, H = 100 d, case mesh (5 / 1.25 mm)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- Beverloo

def width(r: dict) -> float:
    return float(overrides(r)["geometry.orifice_width"])


def fits(D: np.ndarray, W: np.ndarray, rho_b: float, g: float, d: float) -> dict:
    b = beverloo_fit(D, W, rho_b, g, d)
    p = shifted_power_law_fit(D, W, d)
    return {"C": b.C, "k": b.k, "rms": b.rms, "A": p.A, "k_free": p.k, "n": p.n,
            "rms_free": p.rms, "slope": pure_power_law_exponent(D, W)}


def session3_rates() -> dict[float, float]:
    """Session 3's finest-mesh rates (docs/silo/beverloo_fine.csv; natural outlet condition,
    pressure floor 1 rho_p g d, surcharge 50 Pa)."""
    return {round(r["orifice_width_m"], 6): r["mass_flow_rate_kg_per_m_s"]
            for r in read_csv(ROOT / "docs/silo/beverloo_fine.csv")}


def beverloo_blocks(rows: list[dict]) -> tuple[dict[str, list[str]], dict]:
    conv = sorted([r for r in rows if r["converged"]], key=width)
    old = session3_rates()

    def versus(r: dict) -> str:
        before = old.get(round(width(r), 6))
        if before is None:
            return "-"
        now = f"{r['mass_flow_rate'] / before - 1:+.2%}" if r["converged"] else "-"
        return f"{before:.4f} ({now})"

    body = [[f"{width(r) / D_GRAIN:g}", "yes" if r["converged"] else "**no**",
             fmt(r["mass_flow_rate"], ".4f"), versus(r), fmt(r["outflow_solid_fraction"], ".4f"),
             fmt(r["mass_flow_rate"] * PHI_MAX / r["outflow_solid_fraction"], ".4f")
             if r["converged"] else "-",
             fmt(r["newton_iterations"]), fmt(r["cost_in_linear_solves"], ".0f"),
             eps(r["final_eps_hat"]), fmt(r["dofs"]), fmt(r.get("process_time_s"), ".1f"),
             fmt(r["load_mean"], ".1f")] for r in sorted(rows, key=width)]
    runs = table(["D [d]", "converged", "W_dot [kg/(m s)]",
                  "session 3's W_dot (this / session 3 - 1)", "phi_out", "W_dot phi_max/phi_out",
                  "Newton its", "cost [solves]", "final eps_hat", "dofs", "time [s]", "load"],
                 body)
    D = np.array([width(r) for r in conv])
    W = np.array([r["mass_flow_rate"] for r in conv])
    V = W * PHI_MAX / np.array([r["outflow_solid_fraction"] for r in conv])
    series = {}
    for name, lo, hi in (("all", 0, 99), ("6-30", 6, 30), ("12-25", 12, 25)):
        pick = (D / D_GRAIN >= lo - 1e-9) & (D / D_GRAIN <= hi + 1e-9)
        if pick.sum() >= 3 and not any(np.array_equal(pick, s[0]) for s in series.values()):
            series[name] = (pick, fits(D[pick], W[pick], RHO_B, G, D_GRAIN),
                            fits(D[pick], V[pick], RHO_B, G, D_GRAIN))
    fit_rows = []
    for name, (pick, fm, fv) in series.items():
        widths = ", ".join(f"{x / D_GRAIN:g}" for x in D[pick])
        for what, f in (("mass rate W_dot", fm), ("volume flux W_dot phi_max/phi_out", fv)):
            fit_rows.append([f"this session, finest mesh: {widths}", what, f"{f['C']:.3f}",
                             f"{f['k']:.2f}", f"{f['rms']:.2%}", f"**{f['n']:.3f}**",
                             f"{f['k_free']:.2f}", f"{f['rms_free']:.2%}", f"{f['slope']:.3f}"])
    fit_rows.append([f"session 3 (docs/silo/README.md), finest mesh: {SESSION3['widths']}",
                     "mass rate W_dot", f"{SESSION3['C']:.3f}", f"{SESSION3['k']:.2f}", "0.42%",
                     f"**{SESSION3['n']:.3f}**", f"{SESSION3['k_free']:.2f}", "0.06%", "1.629"])
    fit_rows.append([f"session 3, finest mesh: {SESSION3['widths']}",
                     "volume flux W_dot phi_max/phi_out", "-", "-", "-",
                     f"**{SESSION3['n_volume']:.3f}**", "-0.14", "0.06%", "-"])
    fit_table = table(["series (D [d])", "quantity", "C", "k (Beverloo)", "rms", "free n",
                       "k (free)", "rms", "log-log slope"], fit_rows)
    return {"beverloo": runs, "beverloo_fits": fit_table}, {
        "D": D, "W": W, "V": V, "series": series}


def plain_log_ticks(ax, axis: str = "both") -> None:
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    for which in (("x", ax.xaxis), ("y", ax.yaxis)):
        if axis not in ("both", which[0]):
            continue
        which[1].set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 3.0, 5.0)))
        which[1].set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        which[1].set_minor_formatter(NullFormatter())


def beverloo_figure(data: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    if "all" not in data["series"]:
        return
    _, fm, fv = data["series"]["all"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.2), constrained_layout=True,
                             gridspec_kw={"height_ratios": [3, 1.3]}, sharex="col")
    for col, y, f, title in ((0, data["W"], fm, "mass rate W_dot"),
                             (1, data["V"], fv, "volume flux W_dot phi_max / phi_out")):
        ax, res = axes[0, col], axes[1, col]
        x = (data["D"] - f["k"] * D_GRAIN) / D_GRAIN
        ax.loglog(x, y, "ko", label="granflow, finest mesh")
        D_line = np.linspace(data["D"].min(), data["D"].max(), 200)
        xl = (D_line - f["k"] * D_GRAIN) / D_GRAIN
        ax.loglog(xl, f["C"] * RHO_B * math.sqrt(G) * (D_line - f["k"] * D_GRAIN) ** 1.5, "C0-",
                  label=f"Beverloo, n = 3/2: C = {f['C']:.3f}, k = {f['k']:.2f}")
        ax.loglog(xl, f["A"] * (D_line - f["k_free"] * D_GRAIN) ** f["n"], "C3--",
                  label=f"free exponent: n = {f['n']:.3f}, k = {f['k_free']:.2f}")
        ax.set_ylabel(f"{title} [kg/(m s)]")
        ax.set_title(title)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="upper left")
        beverloo = f["C"] * RHO_B * math.sqrt(G) * (data["D"] - f["k"] * D_GRAIN) ** 1.5
        free = f["A"] * (data["D"] - f["k_free"] * D_GRAIN) ** f["n"]
        res.semilogx(x, 100 * (y / beverloo - 1), "C0o-", label="against Beverloo (3/2)")
        res.semilogx(x, 100 * (y / free - 1), "C3s--", mfc="none", label="against free n")
        res.axhline(0, color="k", lw=0.6)
        res.set_ylabel("data / fit - 1 [%]")
        res.set_xlabel(f"D - k d [grain diameters d], k = {f['k']:.2f} (Beverloo fit)")
        res.grid(alpha=0.3, which="both")
        res.legend(fontsize=8)
        plain_log_ticks(ax)
        plain_log_ticks(res, "x")
    fig.suptitle("Flat silo, Coulomb walls 25 deg, surcharge 2 rho_p g d, finest mesh "
                 "(2.5 / 0.625 mm); rho_b = rho_p phi_max = 1500 kg/m^3")
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- hopper, height

def hopper_angle(r: dict) -> float:
    return float(overrides(r)["geometry.half_angle_deg"])


def hopper_mesh(r: dict) -> str:
    return r["label"].rsplit("_", 1)[1]


def flat_references(groups: dict[str, list[dict]]) -> list[tuple[str, dict[str, float]]]:
    """The flat silo beside the hopper (same bin, D = 20 mm, Coulomb 25 deg):
    H = 0.2 m, 50 Pa (the hopper's fill; height group, H = 2 W, case mesh only) and
    H = 0.1 m, 49 Pa on both meshes (robustness group's D = 20 d Coulomb, surcharge 2, on
    the case mesh; the Beverloo group's D = 20 d on the finest)."""
    tall, low = {}, {}
    for r in groups["height"]:
        if abs(overrides(r)["geometry.height"] - 0.2) < 1e-9 and r["converged"]:
            tall["case"] = r["mass_flow_rate"]
    for r in groups["robustness"]:
        if r["label"] == "robust_D20d_coulomb_s49" and r["converged"]:
            low["case"] = r["mass_flow_rate"]
    for r in groups["beverloo"]:
        if abs(width(r) - 0.02) < 1e-9 and r["converged"]:
            low["finest"] = r["mass_flow_rate"]
    return [(name, rates) for name, rates in (("flat silo, H = 0.2 m, 50 Pa", tall),
                                              ("flat silo, H = 0.1 m, 49 Pa", low)) if rates]


def hopper_blocks(rows: list[dict], flat: list[tuple[str, dict[str, float]]]) -> list[str]:
    angles = sorted({hopper_angle(r) for r in rows})
    by = {(hopper_angle(r), hopper_mesh(r)): r for r in rows}
    body = []
    for a in angles:
        line = [f"{a:g}"]
        for mesh in ("case", "finest"):
            r = by.get((a, mesh))
            if r is None:
                line += ["not run", "-", "-", "-", "-"]
                continue
            rate = fmt(r["mass_flow_rate"], ".3f") if r["converged"] else "**failed**"
            line += [rate, f"{fmt(r['newton_iterations'])} / {fmt(r['attempts'])}",
                     fmt(r["cost_in_linear_solves"], ".0f"), eps(r["final_eps_hat"]),
                     f"{fmt(r.get('process_time_s'), '.0f')} ({fmt(r['load_mean'], '.1f')})"]
        c, f = by.get((a, "case")), by.get((a, "finest"))
        both = c and f and c["converged"] and f["converged"]
        line.append(pct(c["mass_flow_rate"] / f["mass_flow_rate"] - 1) if both else "-")
        body.append(line)
    for name, rates in flat:
        line = [f"90 ({name})"]
        for mesh in ("case", "finest"):
            line += [fmt(rates.get(mesh), ".3f"), "-", "-", "-", "-"]
        line.append(pct(rates["case"] / rates["finest"] - 1) if len(rates) == 2 else "-")
        body.append(line)
    head = ["half angle [deg]"]
    for mesh in ("case mesh", "finest mesh"):
        head += [f"{mesh}: W_dot [kg/(m s)]", "its / attempts", "cost", "final eps_hat",
                 "time [s] (load)"]
    head.append("case / finest - 1")
    notes = [f"- failed: {r['label']}: {r['reason']}" for r in rows if not r["converged"]]
    notes.append(f"- {len(rows)} runs, {sum(r['converged'] for r in rows)} converged, "
                 f"{time_text(rows)}, {load_text(rows)}.")
    return table(head, body) + [""] + notes


def hopper_figure(rows: list[dict], flat: list[tuple[str, dict[str, float]]],
                  path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5), constrained_layout=True)
    meshes = (("case", "C0", "case mesh (5 / 1.25 mm)"),
              ("finest", "C3", "finest mesh (2.5 / 0.625 mm)"))
    for mesh, colour, name in meshes:
        mine = sorted([r for r in rows if hopper_mesh(r) == mesh and r["converged"]],
                      key=hopper_angle)
        ax.plot([hopper_angle(r) for r in mine], [r["mass_flow_rate"] for r in mine], "o-",
                color=colour, label=f"hopper, {name}")
        bad = [hopper_angle(r) for r in rows if hopper_mesh(r) == mesh and not r["converged"]]
        for a in bad:
            ax.axvline(a, color=colour, ls=(0, (1, 3)), lw=1)
        if bad:
            ax.plot([], [], color=colour, ls=(0, (1, 3)), label=f"{mesh} mesh failed at this angle")
    for (name, rates), marker in zip(flat, ("*", "D")):
        for mesh, colour, _ in meshes:
            if mesh in rates:
                ax.plot([90], [rates[mesh]], marker, color=colour, ms=9, ls="none",
                        label=f"{name}, {mesh} mesh: {rates[mesh]:.2f}")
    ax.set_xlabel("wall half angle from the vertical [deg] (90 = flat floor)")
    ax.set_ylabel("discharge rate W_dot [kg/(m s)]")
    ax.set_title("Hopper: outlet 20 mm, bin 0.1 m, H = 0.2 m, Coulomb walls 25 deg, "
                 "final eps_hat 1e-6", fontsize=10)
    ax.set_xticks([15, 22.5, 30, 45, 60, 75, 90], ["15", "22.5", "30", "45", "60", "75", "90"])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def height_of(r: dict) -> float:
    return float(overrides(r)["geometry.height"])


def height_blocks(rows: list[dict]) -> list[str]:
    body = [[f"{height_of(r) / 0.1:g}", f"{height_of(r):g}",
             fmt(r["mass_flow_rate"], ".4f") if r["converged"] else "**failed**",
             fmt(r["newton_iterations"]), fmt(r["attempts"]),
             fmt(r["cost_in_linear_solves"], ".0f"), eps(r["final_eps_hat"]), fmt(r["dofs"]),
             fmt(r.get("process_time_s"), ".1f"), fmt(r["load_mean"], ".1f")]
            for r in sorted(rows, key=height_of)]
    out = table(["H / W", "H [m]", "W_dot [kg/(m s)]", "Newton its", "attempts", "cost",
                 "final eps_hat", "dofs", "time [s]", "load"], body)
    rates = [r["mass_flow_rate"] for r in rows if r["converged"] and height_of(r) >= 0.1 - 1e-9]
    if rates:
        spread = (max(rates) - min(rates)) / np.mean(rates)
        out += ["", f"- spread (max - min) / mean over H >= W ({len(rates)} converged heights of "
                f"{len(rows)}): **{spread:.2%}**; mean {np.mean(rates):.3f} kg/(m s)."]
    out += [f"- failed: {r['label']}: {r['reason']}" for r in rows if not r["converged"]]
    out.append(f"- {time_text(rows)} in all, {load_text(rows)}.")
    return out


def height_figure(rows: list[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    ok = sorted([r for r in rows if r["converged"]], key=height_of)
    fig, ax = plt.subplots(figsize=(6.5, 4.2), constrained_layout=True)
    ax.plot([height_of(r) / 0.1 for r in ok], [r["mass_flow_rate"] for r in ok], "ko-")
    rates = [r["mass_flow_rate"] for r in ok]
    if rates:
        ax.set_ylim(min(rates) * 0.98, max(rates) * 1.02)
    ax.set_xlabel("fill height H / W (W = 0.1 m)")
    ax.set_ylabel("discharge rate W_dot [kg/(m s)]")
    ax.set_title("Flat silo D = 20 mm, Coulomb 25 deg, 50 Pa, case mesh", fontsize=10)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- sandglass

def sg_half(r: dict) -> float:
    return round(float(overrides(r)["geometry.orifice_width"]) / 2, 6)


def sg_mesh(r: dict) -> str:
    return r["label"].rsplit("_", 1)[1]


def volume_flux(r: dict):
    if not r["converged"]:
        return None
    return r["mass_flow_rate"] / (SG_RHO_P * r["outflow_solid_fraction"])


def sandglass_data(rows: list[dict], published: dict[float, float]) -> dict:
    halves = sorted({sg_half(r) for r in rows})
    by = {(sg_half(r), sg_mesh(r)): r for r in rows}
    per = []
    for w in halves:
        rs = {m: by.get((w, m)) for m, _ in SG_MESHES}
        q = {m: volume_flux(r) if r else None for m, r in rs.items()}
        finest = q.get("finest")
        within = None
        if finest:
            for m, _ in SG_MESHES:
                if q[m] is not None and abs(q[m] / finest - 1) <= 0.01:
                    within = m
                    break
        per.append({"W": w, "runs": rs, "Q": q, "within": within,
                    "published": published.get(round(w, 6))})
    return {"per": per}


def sandglass_blocks(data: dict) -> list[str]:
    per = data["per"]
    body = []
    for p in per:
        line = [f"{p['W']:g}", f"{2 * p['W']:g}"]
        for m, _ in SG_MESHES:
            r = p["runs"][m]
            line.append(fmt(r["mass_flow_rate"], ".4f") if r and r["converged"] else
                        ("**failed**" if r else "not run"))
        for m, _ in SG_MESHES:
            line.append(fmt(p["Q"][m], ".4f"))
        r = p["runs"]["finest"]
        line.append(fmt(r["outflow_solid_fraction"], ".4f") if r and r["converged"] else "-")
        line.append(fmt(p["published"], ".4f"))
        finest = p["Q"]["finest"]
        line.append(pct(finest / p["published"] - 1) if finest and p["published"] else "-")
        line.append(pct(p["runs"]["finest"]["mass_flow_rate"] / p["published"] - 1)
                    if finest and p["published"] else "-")
        line.append(p["within"] or "-")
        rw = p["runs"].get(p["within"]) if p["within"] else None
        line.append(f"{rw['process_time_s']:.1f} / {rw['wall_time_s']:.1f}" if rw else "-")
        line.append(f"{rw['load_mean']:.1f} / {rw['load_max']:.1f}" if rw else "-")
        body.append(line)
    head = ["W (half)", "orifice 2W", *[f"mass rate, {m}" for m, _ in SG_MESHES],
            *[f"**Q** = volume flux, {m}" for m, _ in SG_MESHES], "phi_out (finest)",
            "Basilisk Q (published, LEVEL 7)", "Q finest / Basilisk - 1",
            "mass rate finest / Basilisk - 1", "coarsest mesh with Q within 1 % of finest",
            "time on it [s]: process / solve", "load on it: mean / max"]
    return table(head, body)


def sandglass_timing(data: dict) -> list[str]:
    per = data["per"]
    out = []
    rows = []
    for m, name in SG_MESHES:
        runs = [p["runs"][m] for p in per if p["runs"][m]]
        ok = [r for r in runs if r["converged"]]
        within = sum(1 for p in per if p["Q"][m] is not None and p["Q"]["finest"]
                     and abs(p["Q"][m] / p["Q"]["finest"] - 1) <= 0.01)
        worst = [abs(p["Q"][m] / p["Q"]["finest"] - 1) for p in per
                 if p["Q"][m] is not None and p["Q"]["finest"]]
        proc = sum(r["process_time_s"] for r in runs)
        solve = sum(r["wall_time_s"] for r in runs)
        rows.append([name, f"{len(ok)} / {len(runs)}", f"{within} / {len(per)}",
                     f"{max(worst):.2%}" if worst else "-",
                     f"{proc:.1f}", f"{solve:.1f}", f"{proc / max(len(runs), 1):.1f}",
                     f"{proc / BASILISK_L7_S:.2f}",
                     fmt(np.median([r['newton_iterations'] for r in ok]) if ok else None, ".0f"),
                     fmt(np.median([r['cost_in_linear_solves'] for r in ok]) if ok else None,
                         ".0f"),
                     load_text(runs).replace("1-minute load ", "")])
    out += table(["mesh (bulk / wall cell)", "converged", "Q within 1 % of finest",
                  "largest |Q / Q_finest - 1|", "six orifices: process time [s]",
                  "solve time (summary wall_time_s) [s]", "per orifice [s]",
                  f"six orifices / Basilisk's one at LEVEL 7 ({BASILISK_L7_S} s)",
                  "median Newton its", "median cost [solves]", "load"], rows)
    return out


def sandglass_fit_blocks(data: dict) -> tuple[list[str], dict]:
    per = data["per"]
    fitted = {}
    series = [("Basilisk, published (LEVEL 7)", [p for p in per if p["published"]],
               lambda p: p["published"])]
    for m, name in SG_MESHES:
        series.append((f"granflow Q (volume flux), {m} mesh", [p for p in per if p["Q"][m]],
                       lambda p, m=m: p["Q"][m]))
    series.append(("granflow mass rate, finest mesh", [p for p in per if p["Q"]["finest"]],
                   lambda p: p["runs"]["finest"]["mass_flow_rate"]))
    rows = []
    for name, pick, value in series:
        if len(pick) < 3:
            continue
        D = np.array([2 * p["W"] for p in pick])
        Q = np.array([value(p) for p in pick])
        f = fits(D, Q, 1.0, SG_G, SG_D)
        fitted[name] = (D, Q, f)
        rows.append([name, f"{len(pick)}", f"{f['C']:.3f}", f"{f['k']:.2f}", f"{f['rms']:.2%}",
                     f"{f['n']:.3f}", f"{f['k_free']:.2f}", f"{f['rms_free']:.2%}",
                     f"{f['slope']:.3f}"])
    return table(["series", "orifices", "C", "k", "rms", "free n", "k (free)", "rms",
                  "log-log slope"], rows), fitted


def sandglass_figure(fitted: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5), constrained_layout=True)
    styles = {"Basilisk, published (LEVEL 7)": ("k", "s"),
              "granflow Q (volume flux), case mesh": ("C1", "o"),
              "granflow Q (volume flux), fine mesh": ("C2", "o"),
              "granflow Q (volume flux), finest mesh": ("C3", "o"),
              "granflow mass rate, finest mesh": ("C0", "^")}
    for name, (colour, marker) in styles.items():
        if name not in fitted:
            continue
        D, Q, f = fitted[name]
        ax.plot(D, Q, marker, color=colour, ls="none", mfc="none" if marker == "^" else colour,
                label=name)
        Dl = np.linspace(D.min() * 0.95, D.max() * 1.03, 200)
        ax.plot(Dl, f["C"] * np.sqrt(SG_G) * (Dl - f["k"] * SG_D) ** 1.5, color=colour, lw=1,
                ls="-" if marker != "^" else ":",
                label=f"  Beverloo fit: C = {f['C']:.3f}, k = {f['k']:.2f}")
    ax.set_xlabel("orifice width 2W (grain diameter d = 1/30, box 5 wide)")
    ax.set_ylabel("Q (volume per unit time and depth)")
    ax.set_title("Basilisk's granular_sandglass: Q = C sqrt(g) (2W - k d)^(3/2), rho_b = 1",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- stages

STAGE_RUNS = (("robust_D20d_coulomb_s49", "silo D = 20 d, case mesh"),
              ("beverloo_D20d", "silo D = 20 d, finest"),
              ("hopper_30deg_case", "hopper 30 deg, case mesh"),
              ("hopper_30deg_finest", "hopper 30 deg, finest"),
              ("sandglass_W0.31325_case", "sandglass 0.6265, case"),
              ("sandglass_W0.31325_finest", "sandglass 0.6265, finest"))


def stage_blocks(docs: Path) -> list[str]:
    stages = read_csv(docs / "stages.csv")
    for st in stages:
        st["converged"] = str(st["converged"]) == "True"
        st["load"] = None if st["load"] in (None, "") else float(st["load"])
    present = {st["label"] for st in stages}
    labels = [(label, title) for label, title in STAGE_RUNS if label in present]
    if not labels:
        return ["no stages.csv"]
    return per_eps_table(labels, stages)


# --------------------------------------------------------------------------- README

def published() -> dict[float, float]:
    with (ROOT / "docs/silo/sandglass/published_WQ.csv").open() as stream:
        return {round(float(r["W"]), 6): float(r["Q"]) for r in csv.DictReader(stream)}


def write_readme(path: Path, blocks: dict[str, list[str]]) -> None:
    text = path.read_text() if path.exists() else "# Silo matrix\n\n" + "\n\n".join(
        f"<!-- begin:{name} -->\n<!-- end:{name} -->" for name in blocks) + "\n"
    for name, lines in blocks.items():
        begin, end = f"<!-- begin:{name} -->", f"<!-- end:{name} -->"
        if begin not in text:
            text += f"\n{begin}\n{end}\n"
        head, rest = text.split(begin, 1)
        tail = rest.split(end, 1)[1]
        text = head + begin + "\n" + "\n".join(lines) + "\n" + end + tail
    path.write_text(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", type=Path, default=ROOT / "docs" / "silo" / "matrix")
    parser.add_argument("--runs", type=Path, default=ROOT / "results" / "silo_matrix")
    parser.add_argument("--extract", action="store_true",
                        help="stages.csv and runs_extra.csv from the run folders first")
    args = parser.parse_args(argv)
    docs = args.docs
    if args.extract:
        labels = [r["label"] for g in GROUPS for r in read_csv(docs / f"matrix_{g}.csv")]
        extract(args.runs, docs, labels)
    groups, _ = load_all(docs)
    blocks: dict[str, list[str]] = {}
    if groups["robustness"]:
        blocks.update(robustness_blocks(groups["robustness"]))
        robustness_figure(groups["robustness"], docs / "robustness.png")
    if groups["beverloo"]:
        more, data = beverloo_blocks(groups["beverloo"])
        blocks.update(more)
        blocks["beverloo_cost"] = [f"- {len(groups['beverloo'])} runs, "
                                   f"{sum(r['converged'] for r in groups['beverloo'])} "
                                   f"converged, {time_text(groups['beverloo'])}, "
                                   f"{load_text(groups['beverloo'])}."] + [
            f"- failed: {r['label']}: {r['reason']}" for r in groups["beverloo"]
            if not r["converged"]]
        beverloo_figure(data, docs / "beverloo.png")
    if groups["hopper"]:
        flat = flat_references(groups)
        blocks["hopper"] = hopper_blocks(groups["hopper"], flat)
        hopper_figure(groups["hopper"], flat, docs / "hopper.png")
    if groups["height"]:
        blocks["height"] = height_blocks(groups["height"])
        height_figure(groups["height"], docs / "height.png")
    if groups["sandglass"]:
        data = sandglass_data(groups["sandglass"], published())
        blocks["sandglass"] = sandglass_blocks(data)
        blocks["sandglass_timing"] = sandglass_timing(data)
        fit_table, fitted = sandglass_fit_blocks(data)
        blocks["sandglass_fits"] = fit_table
        sandglass_figure(fitted, docs / "sandglass.png")
    blocks["stages"] = stage_blocks(docs)
    write_readme(docs / "README.md", blocks)
    print(f"wrote {docs / 'README.md'} ({', '.join(blocks)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
