"""`sma-lab reproduce` section "identification": Table 2 on the rig and the real NiTi Flexinol study."""

from __future__ import annotations

from ..identify.fit import EXTEND_ROUNDS, HEADLINE_RESTARTS, fit
from ..identify.objective import PAPER_FIXED
from ..identify.pso import PSOOptions
from ..io import FLEXINOL_STRESSES_MPA, load_flexinol, load_rig_csv
from ..metrics import fit_metrics
from ..params import HYSTERESIS_NAMES, HysteresisParams
from ..viz import COLORS, new_figure, savefig


def _m(metrics: dict, params: HysteresisParams, res=None) -> dict:
    out = {**{k: float(metrics[k]) for k in ("rmse", "aae", "mrde_pct")},
           "params": {n: float(v) for n, v in zip(HYSTERESIS_NAMES, params.to_array(), strict=True)}}
    if res is not None:  # how the fit was got: the seed kept, every restart, parameters on a bound
        out.update(res.provenance())
    return out


def reproduce_section(out_dir, quick: bool) -> dict:
    """Table 2 on the rig's record (GPI and SGPI, rho = 10 as Table 1) and the Flexinol study
    (SGPI trained on the recovered strain at 100 MPa, validated on the other stresses).

    Writes identification_rig.png and identification_flexinol.png into out_dir.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        Where the figures go.
    quick : bool
        Small swarm and refinement budgets for a smoke run.

    Returns
    -------
    dict
        {"rig": {model: metrics, params and how the fit was got (seed kept, restarts, on_bound)},
        "rig_controller_model": the pipeline's fit (rmse, fitted_against, params, source, seed,
        restarts, on_bound, extensions), "flexinol": {...}}. Full runs keep the best of
        HEADLINE_RESTARTS swarm runs of each fit, its box extended where it ended on a bound
        (EXTEND_ROUNDS); quick runs one, in the preset box.
    """
    from pathlib import Path

    from ..pipeline import identify_rig

    out_dir = Path(out_dir)
    opts = PSOOptions(n_particles=20, iters=40) if quick else PSOOptions()
    nfev = 15 if quick else 100
    rec = load_rig_csv()
    T, y = rec.temperature_degC, rec.stiffness_N_per_m
    restarts, extend = (1, 0) if quick else (HEADLINE_RESTARTS, EXTEND_ROUNDS)
    fits = {m: fit(T, y, m, fixed=PAPER_FIXED, options=opts, max_nfev=nfev, seed=0, restarts=restarts,
                   extend=extend) for m in ("gpi", "sgpi")}
    flex = {s: load_flexinol(s) for s in FLEXINOL_STRESSES_MPA}
    train = 100
    f_flex = fit(flex[train]["T"], flex[train]["recovered"], "sgpi", options=opts, max_nfev=nfev, seed=0,
                 restarts=restarts, extend=extend)
    validate = {str(s): _m(fit_metrics(d["recovered"], f_flex.predict(d["T"])), f_flex.params)
                for s, d in flex.items() if s != train}
    _figures(out_dir, T, y, fits, flex, f_flex, train)
    # The rig's controllers use another fit of the same kind of run: the pipeline's, against the
    # spring's temperature reconstructed by the thermal fit (Table 2 above fits against the
    # thermocouple's readings, as the paper's authors did); reported beside it.
    ctrl = identify_rig()
    return {"rig": {m: _m(f.metrics, f.params, f) for m, f in fits.items()},
            "rig_controller_model": {"rmse": float(ctrl.sgpi_rmse), "fitted_against": ctrl.against,
                                     "params": {k: float(v) for k, v in vars(ctrl.preset.hysteresis).items()},
                                     "source": ctrl.preset.source, **ctrl.sgpi_fit},
            "flexinol": {"train_MPa": train, "sgpi": {"train": _m(f_flex.metrics, f_flex.params, f_flex),
                                                      "validate": validate}}}


def _figures(out_dir, T, y, fits, flex, f_flex, train) -> None:
    from matplotlib import colormaps

    fig = new_figure((10, 4))
    ax = fig.subplots(1, 2)
    ax[0].plot(T, y, ".", color=COLORS["measured"], ms=3, label="rig (measured)")
    for m, f in fits.items():
        yf = f.predict(T)
        ax[0].plot(T, yf, color=COLORS[m], label=f"{m.upper()} (RMSE {f.metrics['rmse']:.2f} N/m)")
        ax[1].plot(yf - y, color=COLORS[m], label=m.upper())
    ax[0].set(xlabel="measured temperature [degC]", ylabel="stiffness [N/m]", title="Rig identification")
    ax[1].set(xlabel="sample", ylabel="model - measured [N/m]", title="Errors (Fig. 7b)")
    ax[0].legend()
    ax[1].legend()
    savefig(fig, out_dir / "identification_rig.png")
    fig = new_figure((6, 4))
    ax = fig.subplots()
    for i, (s, d) in enumerate(flex.items()):
        col = colormaps["viridis"](i / (len(flex) - 1))
        label = f"{s} MPa" + (" (train)" if s == train else "")
        ax.plot(d["T"], d["recovered"], ".", ms=2, color=col, label=label)
    d = flex[train]  # one model for every stress: draw it once
    ax.plot(d["T"], f_flex.predict(d["T"]), "-", lw=1.2, color=COLORS["truth"],
            label=f"SGPI fitted at {train} MPa")
    ax.set(xlabel="temperature [degC]", ylabel="recovered strain [-]", title="Flexinol: SGPI fit at 100 MPa")
    ax.legend()
    savefig(fig, out_dir / "identification_flexinol.png")
