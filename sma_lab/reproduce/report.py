"""The reproduction report: every table of the paper beside the kit's numbers, as HTML.

Built from results.json (the contract keys of `sma-lab reproduce`) and the figures in the same
folder; each difference carries its one-line reason. A section that was not run says so.
"""

from __future__ import annotations

import html
from pathlib import Path

from .. import paper as P
from ..io import atomic_write_text
from ..metrics import DEFAULT_CYCLE_S

REASONS = {
    "y0": "the formulas (and the printed, rounded w0) give 80.617; the paper prints 80.6190",
    "y_max": "the SGPI's peak grows with the number of samples (bias accumulated per step); "
             "the exact GPI peaks at 152.31",
    "table2": "the paper's bench data are not public: the kit fits its virtual rig, a different spring",
    "table3": "the measured MSE fits R_c = diag(0.5^2, 0.5^2); the printed 0.25^2 gives a quarter of it",
    "table4": "the kit averages over seeds; the paper reports one run",
    "table5": "step lengths, settling band and tuning are not given in the paper; "
              "the kit documents its own choices (notebook 06). In paper mode the plant draws the paper's "
              "process noise Q_c on its operators (0.01 a sample), which keeps every controller's steady "
              "error at 0.6-0.8 N/m, the Oracle's too; with the sensors' noise alone the kit's steady "
              "errors (EKF-MPC 0.06-0.21, PI 0.12 N/m) are of the paper's size (0.14, 0.34): the paper "
              "does not say which process noise its control runs drew (docs/control_scores.md, "
              "\"Which part of the noise costs what\"). The paper's EKF-MPC average (2.55 N/m) is below "
              "the kit's Oracle (2.91), the best input found for the kit's plant: on its heating steps "
              "(0.91 and 1.97 N/m on 90 -> 110 and 110 -> 150) below any input found with a 2 A supply "
              "and no process noise (1.70, 2.86), on its cooling steps above every kit controller: its "
              "plant heats faster than its printed model allows with the kit's 1 A supply (the paper "
              "prints no u_max; docs/control_scores.md, \"Paper mode beside the paper's Table 5\")",
}


def _fmt(v, digits=5):
    if v is None:
        return "-"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.0f}"
    return html.escape(str(v))


def _table(head, rows) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"


def _missing(name):
    return f"<p><em>Section '{name}' was not part of this run.</em></p>"


def _model(res) -> str:
    m = res.get("model")
    if not m:
        return _missing("model")
    rows = [("y0 at 20 degC [N/m]", P.MODEL["y0"], m["y0"], REASONS["y0"]),
            ("loop minimum [N/m]", P.MODEL["y_min"], m["y_min"], ""),
            ("loop maximum [N/m]", P.MODEL["y_max"], m["y_max"], REASONS["y_max"]),
            ("max |SGPI - GPI| [N/m]", "-", m["sgpi_gpi_max_abs_diff"], REASONS["y_max"])]
    return _table(("quantity", "paper", "kit", "reason"), rows)


def _identification(res) -> str:
    ident = res.get("identification")
    if not ident:
        return _missing("identification")
    rows = []
    for model in ("sgpi", "gpi"):
        kit = ident.get("rig", {}).get(model, {})
        for k in ("rmse", "aae", "mrde_pct"):
            rows.append((f"{model.upper()} {k}", P.TABLE2[model][k], kit.get(k), REASONS["table2"]))
    ctrl = ident.get("rig_controller_model")
    if ctrl:
        rows.append(("SGPI rmse, the rig controllers' model", P.TABLE2["sgpi"]["rmse"], ctrl.get("rmse"),
                     "fitted against the spring's temperature reconstructed by the thermal fit, not the "
                     "lagging thermocouple (sma_lab.pipeline.identify_rig)"))
    out = _table(("Table 2", "paper", "kit (rig)", "reason"), rows)
    for name, fit in [(m.upper(), ident.get("rig", {}).get(m, {})) for m in ("sgpi", "gpi")] + \
            [("the rig controllers' SGPI", ctrl or {})]:
        if fit.get("restarts"):  # how the fit was got: the best of several swarm runs
            edge = ", ".join(fit.get("on_bound") or []) or "none"
            moved = "; ".join(m for e in fit.get("extensions") or [] for m in e["extended"])
            ext = f"; its box extended where it ended on a bound ({moved})" if moved else ""
            out += (f"<p>{html.escape(name)}: the best of {len(fit['restarts'])} swarm runs (seed "
                    f"{fit.get('seed')} kept){html.escape(ext)}; on a bound of the box: "
                    f"{html.escape(edge)}.</p>")
    flex = ident.get("flexinol")
    if flex:
        fr = [("train", flex.get("train_MPa"), *(flex["sgpi"]["train"].get(k) for k in ("rmse", "mrde_pct")))]
        fr += [(f"validate {s} MPa", s, m.get("rmse"), m.get("mrde_pct"))
               for s, m in flex["sgpi"].get("validate", {}).items()]
        out += "<h3>Real NiTi Flexinol data (recovered strain)</h3>" + _table(
            ("set", "stress [MPa]", "RMSE", "MRDE %"), fr)
    return out


def _ekf(res) -> str:
    e = res.get("ekf")
    if not e:
        return _missing("ekf")
    rows = []
    for reading, kit in e.get("table3", {}).items():
        for k in ("T_measured", "T_estimated", "y_measured", "y_estimated"):
            rows.append((f"{reading}: {k}", P.TABLE3[k], kit.get(k), REASONS["table3"]))
    out = f"<p>Monte Carlo over {e.get('seeds')} seeds.</p>"
    out += _table(("Table 3 (MSE)", "paper", "kit", "reason"), rows)
    rows = [(f"Q_a x {s}: {k}", P.TABLE4[s][k], e.get("table4", {}).get(s, {}).get(k), REASONS["table4"])
            for s in ("0.1", "1", "10") for k in ("T", "y", "w_norm")]
    out += _table(("Table 4 (MSE)", "paper", "kit", "reason"), rows)
    conv = e.get("init_convergence_s", {})
    out += _table(("initial guess [degC]", "paper [s]", "kit [s]"),
                  [(g, P.EKF_CONVERGENCE_S, conv.get(g)) for g in ("20", "40", "60")])
    return out


def _interleave(paper_row, kit: dict) -> list:
    """paper, kit, paper, kit, ... over Table 5's four columns."""
    kit_row = [kit.get(k) for k in P.TABLE5_COLUMNS]
    return [x for pair in zip(paper_row, kit_row, strict=True) for x in pair]


def _control(res) -> str:
    c = res.get("control")
    if not c:
        return _missing("control")
    out = ""
    for plant in ("paper", "rig"):
        if plant not in c:
            continue
        rows = []
        for ctrl in ("EKF-MPC", "PID", "Feedforward"):
            steps = c[plant].get(ctrl, {}).get("steps", [])
            for i, s in enumerate(steps):
                paper = P.TABLE5[ctrl][i] if i < len(P.TABLE5[ctrl]) else (None,) * 4
                rows.append((ctrl, f"{s.get('from')} -> {s.get('to')}", *_interleave(paper, s)))
            avg = c[plant].get(ctrl, {}).get("average", {})
            rows.append((ctrl, "average", *_interleave(P.TABLE5_AVERAGE[ctrl], avg)))
        head = ("controller", "step", "overshoot % paper", "kit", "settling s paper", "kit",
                "RMSE paper", "kit", "steady error paper", "kit")
        out += f"<h3>Table 5, {plant} plant</h3>" + _table(head, rows)
        dist = c.get("details", {}).get(plant, {}).get("oracle", {}).get("distance", {})
        srows = []
        for ctrl in ("EKF-MPC", "PID", "Feedforward", "Oracle"):
            e = c[plant].get(ctrl)
            if not e:
                continue
            ci = e.get("rmse_ci95") or [None, None]
            a = e.get("average", {})
            srows.append((ctrl, a.get("rmse"), ci[0], ci[1], e.get("seeds"),
                          dist.get(ctrl, {}).get("rmse_minus_oracle", "-" if ctrl == "Oracle" else None),
                          a.get("steady_error"), a.get("input_tv"), a.get("limit_cycle_pp_max")))
        if srows:
            head = ("row", "average RMSE [N/m]", "95 % low", "95 % high", "seeds", "minus Oracle [N/m]",
                    "steady error [N/m]", "input TV per level [A^2]",
                    "worst limit cycle, any seed and level [N/m]")
            out += _table(head, srows)
    step_s = (c.get("scenario") or {}).get("step_s")
    if isinstance(step_s, (int, float)) and step_s < 2 * DEFAULT_CYCLE_S:
        # the limit cycle is judged on a level's last DEFAULT_CYCLE_S: on short levels (a quick run)
        # that window starts too close to the step to tell a cycle from the step's transient
        where = ("covers the whole level, the step included" if step_s <= DEFAULT_CYCLE_S else
                 f"starts only {_fmt(step_s - DEFAULT_CYCLE_S)} s after the step")
        out += (f"<p>Levels of {_fmt(step_s)} s: the limit-cycle window (a level's last "
                f"{_fmt(DEFAULT_CYCLE_S)} s) {where}, so the limit-cycle column can measure the step's "
                "transient rather than a cycle; the full run's 40 s levels judge the hold alone.</p>")
    out += f"<p>{html.escape(REASONS['table5'])}.</p>"
    ms = c.get("mpc_solve_ms", {})
    out += _table(("MPC time per step", "paper [ms]", "kit [ms]"),
                  [("median", P.MPC_STEP_MS, ms.get("median")), ("p95", "-", ms.get("p95")),
                   ("max", "-", ms.get("max"))])
    out += f"<p>MPC solver failures: {_fmt(c.get('mpc_failures'))}.</p>"
    return out


CSS = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}"
       "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.25em .6em;"
       "text-align:right}td:first-child,th:first-child,td:last-child{text-align:left}"
       "img{max-width:100%;border:1px solid #eee;margin:.5em 0}")


def write_report(results: dict, out_dir) -> Path:
    """Write out_dir/report.html (atomically) from the results dict and the PNG figures in out_dir.

    Parameters
    ----------
    results : dict
        The content of results.json.
    out_dir : str or pathlib.Path
        The folder of the figures and the report.

    Returns
    -------
    pathlib.Path
        The report's path.
    """
    out_dir = Path(out_dir)
    parts = [f"<h1>sma-lab reproduction report</h1><p>sma_lab {_fmt(results.get('sma_lab_version'))}"
             f"{' (quick run: small budgets)' if results.get('quick') else ''}.</p>"]
    for title, fn in (("Model check values (Section 4, Table 1)", _model),
                      ("Identification (Table 2)", _identification),
                      ("Extended Kalman filter (Tables 3-4, Figures 10-11)", _ekf),
                      ("Control (Table 5, Figure 12)", _control)):
        parts.append(f"<h2>{html.escape(title)}</h2>{fn(results)}")
    figs = sorted(p.name for p in out_dir.glob("*.png"))
    if figs:
        parts.append("<h2>Figures</h2>" + "".join(
            f"<figure><img src='{html.escape(f)}' alt='{html.escape(f)}'><figcaption>{html.escape(f)}"
            "</figcaption></figure>" for f in figs))
    return atomic_write_text(out_dir / "report.html",
                             f"<!doctype html><html><head><meta charset='utf-8'><title>sma-lab report</title>"
                             f"<style>{CSS}</style></head><body>{''.join(parts)}</body></html>\n",
                             overwrite=True)
