"""The paper's Figures 4-15 for any recorded episode, a policy comparison and Table 1, as PNG.

Matplotlib's object API with the Agg canvas (no pyplot, no display, no global
state). Every figure has a title, axis labels with units and a legend or a
per-agent panel title. Per policy (file names ``<label>_<kind>.png``):

=============================== ============================================ ===============
kind                            content                                      paper
=============================== ============================================ ===============
``tip``                         ``x_i(l)`` vs ``t`` with ``a_i l theta_d``   Fig. 4 / 8
``angle``                       ``theta_i`` with ``a_i theta_d``             Fig. 5 / 9
``vibration``                   heat maps of ``y_i(s, t)`` (time x s)        Fig. 6 / 7
``constraint_input1``           ``beta_1,i`` with the bounds, ``alpha_1,i``  Fig. 10
``constraint_input2``           ``beta_2,i`` with the bounds, ``alpha_2,i``  Fig. 11
``intervals_input1``            inter-event intervals of input 1 (stems)     Fig. 12
``intervals_input2``            inter-event intervals of input 2 (stems)     Fig. 13
``inputs_input1``               continuous, event-held and actual input 1    Fig. 14
``inputs_input2``               continuous, event-held and actual input 2    Fig. 15
=============================== ============================================ ===============

and, for a run, ``summary.png`` (the policies' key metrics side by side) and,
with Table 1, ``table1.png``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no display, ever; harmless if already set

import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.colors import SymLogNorm  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from flexmas_env.analysis.trajectory import inter_event_times  # noqa: E402

__all__ = [
    "FIGURE_KINDS",
    "PAPER_FIGURES",
    "policy_figures",
    "summary_figure",
    "table1_figure",
]

#: The per-policy figure kinds, in order.
FIGURE_KINDS: tuple[str, ...] = (
    "tip",
    "angle",
    "vibration",
    "constraint_input1",
    "constraint_input2",
    "intervals_input1",
    "intervals_input2",
    "inputs_input1",
    "inputs_input2",
)

#: kind -> the paper's figure numbers (uncontrolled, controlled).
PAPER_FIGURES: Mapping[str, str] = {
    "tip": "Figs. 4 and 8",
    "angle": "Figs. 5 and 9",
    "vibration": "Figs. 6 and 7",
    "constraint_input1": "Fig. 10",
    "constraint_input2": "Fig. 11",
    "intervals_input1": "Fig. 12",
    "intervals_input2": "Fig. 13",
    "inputs_input1": "Fig. 14",
    "inputs_input2": "Fig. 15",
}

_INPUT_NAME = ("input 1 (tip force)", "input 2 (hub torque)")
_INPUT_UNIT = ("N", "N m")
_ALPHA_UNIT = ("m", "rad")
_DPI = 100


def _new(figsize: tuple[float, float], constrained: bool = True) -> Figure:
    """A figure on an Agg canvas; ``constrained=False`` for the fixed layouts (faster)."""
    fig = Figure(figsize=figsize, dpi=_DPI, layout="constrained" if constrained else None)
    FigureCanvasAgg(fig)
    return fig


def _fixed(
    fig: Figure,
    left: float,
    right: float,
    wspace: float = 0.2,
    hspace: float = 0.5,
    top_in: float = 0.8,
    bottom_in: float = 0.6,
) -> None:
    """Fixed margins (``top_in``, ``bottom_in`` in inches): the per-policy figures all have
    the same few layouts, and the constrained layout engine costs ~0.3 s per figure."""
    h = fig.get_figheight()
    fig.subplots_adjust(
        left=left,
        right=right,
        top=1.0 - top_in / h,
        bottom=bottom_in / h,
        wspace=wspace,
        hspace=hspace,
    )


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI, facecolor="white")
    return path


def _agent_label(traj: Any, i: int) -> str:
    a = float(traj.gauge[i])
    return f"agent {i + 1} (a={'+' if a > 0 else '-'}1)"


def _colors(n: int) -> list[Any]:
    cmap = matplotlib.colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _grid(n: int) -> tuple[int, int]:
    cols = min(3, n)
    return math.ceil(n / cols), cols


def _panels(fig: Figure, n: int, sharex: bool = True, sharey: bool = False) -> list[Any]:
    rows, cols = _grid(n)
    axes = fig.subplots(rows, cols, sharex=sharex, sharey=sharey, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return list(axes[:n])


def _references(ax: Any, values: np.ndarray, label: str) -> None:
    for j, v in enumerate(np.unique(np.round(values, 12))):
        ax.axhline(v, color="k", ls="--", lw=1.0, label=label if j == 0 else None)


def _tracking(traj: Any, title: str, path: Path, which: str) -> Path:
    fig = _new((10, 5.5), constrained=False)
    _fixed(fig, 0.08, 0.79, top_in=0.45)
    ax = fig.add_subplot()
    y = np.asarray(traj.x_tip if which == "tip" else traj.theta)
    colors = _colors(traj.n_agents)
    for i in range(traj.n_agents):
        ax.plot(traj.t, y[:, i], color=colors[i], lw=1.3, label=_agent_label(traj, i))
    refs = np.asarray(traj.references)[:, 1 if which == "tip" else 0]
    if which == "tip":
        _references(ax, refs, r"reference $a_i\,l\,\theta_d$")
        ax.set_ylabel(r"tip displacement $x_i(l)$ [m]")
    else:
        _references(ax, refs, r"reference $a_i\,\theta_d$")
        ax.set_ylabel(r"hub angle $\theta_i$ [rad]")
    ax.set_xlabel("time t [s]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=9)
    return _save(fig, path)


def _vibration(traj: Any, title: str, path: Path) -> Path:
    prof = np.asarray(traj.profiles)  # (P, N, n + 1)
    pt = np.asarray(traj.profile_t)
    s = np.asarray(traj.s)
    N = traj.n_agents
    vmax = float(np.nanmax(np.abs(prof))) if prof.size else 0.0
    vmax = vmax if vmax > 0 and math.isfinite(vmax) else 1e-9
    rows, _ = _grid(N)
    fig = _new((12, 2.8 * rows + 1.0), constrained=False)
    _fixed(fig, 0.06, 0.98, wspace=0.08, hspace=0.3)
    axes = _panels(fig, N, sharex=True, sharey=True)
    t1 = pt[-1] if pt.size > 1 else traj.t[-1]
    # symmetric log colours: the start-up transient and the residual vibration (100-1000x
    # smaller) are both visible; linear within +-linthresh
    norm = SymLogNorm(linthresh=max(vmax / 300.0, 1e-12), vmin=-vmax, vmax=vmax, base=10)
    im = None
    for i, ax in enumerate(axes):
        im = ax.imshow(
            prof[:, i, :].T,
            origin="lower",
            aspect="auto",
            extent=(float(pt[0]), float(t1), float(s[i, 0]), float(s[i, -1])),
            cmap="RdBu_r",
            norm=norm,
            interpolation="nearest",
        )
        ax.set_title(f"{_agent_label(traj, i)}: max|y| = {np.abs(prof[:, i]).max():.3g} m")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("position s [m]")
        ax.label_outer()
    if im is not None:
        cbar = fig.colorbar(
            im, ax=axes, label=r"deflection $y_i(s,t)$ [m] (symmetric log scale)", shrink=0.9
        )
        lin = float(norm.linthresh)
        decades = range(math.ceil(math.log10(lin)), math.floor(math.log10(vmax)) + 1)
        ticks = sorted([0.0, *(10.0**e for e in decades), *(-(10.0**e) for e in decades)])
        cbar.set_ticks(ticks)
    fig.suptitle(title)
    return _save(fig, path)


def _constraint(traj: Any, m: int, title: str, path: Path) -> Path:
    fig = _new((10, 7), constrained=False)
    _fixed(fig, 0.08, 0.79, hspace=0.25, top_in=0.9)
    ax_b, ax_a = fig.subplots(2, 1, sharex=True)
    colors = _colors(traj.n_agents)
    beta = np.asarray(traj.beta)[:, :, m]
    alpha = np.asarray(traj.alpha)[:, :, m]
    h_lo, h_hi = float(traj.h_lo[m]), float(traj.h_hi[m])
    for i in range(traj.n_agents):
        lab = _agent_label(traj, i)
        ax_b.plot(traj.t, beta[:, i], color=colors[i], lw=1.2, label=lab)
        ax_a.plot(traj.t, alpha[:, i], color=colors[i], lw=1.2, label=lab)
    ax_b.axhline(h_hi, color="r", ls="--", lw=1.2, label=f"bounds +{h_hi:g} / -{h_lo:g}")
    ax_b.axhline(-h_lo, color="r", ls="--", lw=1.2)
    h = np.where(beta > 0, h_hi, h_lo)
    ratio = float(np.nanmax(np.abs(beta) / h)) if beta.size else 0.0
    ax_b.set_title(
        rf"$\beta_{{{m + 1},i}}$ and the output constraint (8): max $|\beta|/h$ = {ratio:.3g}"
    )
    unit = _ALPHA_UNIT[m]
    ax_b.set_ylabel(rf"$\beta_{{{m + 1},i}}$ [{unit}]")
    ax_a.set_ylabel(rf"$\alpha_{{{m + 1},i}}$ [{unit}]")
    ax_a.set_title(rf"tracking error $\alpha_{{{m + 1},i}}$ (6)")
    ax_a.set_xlabel("time t [s]")
    for ax in (ax_b, ax_a):
        ax.grid(alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def _intervals(traj: Any, m: int, title: str, path: Path) -> Path:
    N = traj.n_agents
    rows, _ = _grid(N)
    fig = _new((12, 2.8 * rows + 1.0), constrained=False)
    _fixed(fig, 0.06, 0.98, wspace=0.08, hspace=0.3)
    axes = _panels(fig, N, sharex=True, sharey=True)
    ivals = inter_event_times(np.asarray(traj.triggered), traj.sample_time)
    colors = _colors(N)
    counts = np.asarray(traj.triggered).sum(axis=0)
    t_end = float(traj.t[-1])
    top = max((float(ivals[i][m][:, 1].max()) for i in range(N) if len(ivals[i][m])), default=1.0)
    for i, ax in enumerate(axes):
        iv = ivals[i][m]
        if iv.shape[0]:
            # the stems as one NaN-separated line (a LineCollection of thousands is slow)
            xs = np.repeat(iv[:, 0], 3)
            ys = np.column_stack([np.zeros(len(iv)), iv[:, 1], np.full(len(iv), np.nan)]).ravel()
            ax.plot(xs, ys, color=colors[i], lw=0.8)
            ax.plot(iv[:, 0], iv[:, 1], "o", color=colors[i], ms=2.5, label="interval")
            ax.set_title(
                f"{_agent_label(traj, i)}: {int(counts[i, m])} events, "
                f"min {iv[:, 1].min() * 1e3:.3g} ms"
            )
            ax.legend(loc="upper right", fontsize=8)
        else:
            ax.text(
                0.5, 0.5, "fewer than 2 events", ha="center", va="center", transform=ax.transAxes
            )
            ax.set_title(f"{_agent_label(traj, i)}: {int(counts[i, m])} events")
        ax.set_xlim(0.0, max(t_end, 1e-9))
        ax.set_ylim(0.0, 1.08 * top)  # shared: every agent's longest interval is visible
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.set_xlabel(r"event time $t_h$ [s]")
        ax.set_ylabel(r"$t_{h+1}-t_h$ [s]")
        ax.grid(alpha=0.3)
        ax.label_outer()
    fig.suptitle(title)
    return _save(fig, path)


def _inputs(traj: Any, m: int, title: str, path: Path) -> Path:
    N = traj.n_agents
    rows, _ = _grid(N)
    fig = _new((12, 2.8 * rows + 1.2), constrained=False)
    _fixed(fig, 0.06, 0.98, wspace=0.22, hspace=0.3)
    axes = _panels(fig, N, sharex=True, sharey=False)
    ts = np.asarray(traj.t_step)
    held = np.asarray(traj.command)[:, :, m]
    u = np.asarray(traj.u)[:, :, m]
    cont = None if traj.continuous_command is None else np.asarray(traj.continuous_command)[:, :, m]
    unit = _INPUT_UNIT[m]
    clipped_any = False
    for i, ax in enumerate(axes):
        ax.plot(
            ts, held[:, i], color="C0", lw=1.1, drawstyle="steps-post", label="event-held command"
        )
        ax.plot(ts, u[:, i], color="C3", lw=1.0, label="actual (after backlash, saturation)")
        if cont is not None:  # on top, thin: visible where the held command departs from it
            ax.plot(
                ts,
                cont[:, i],
                color="k",
                lw=0.6,
                alpha=0.8,
                label="continuous (time-triggered) v",
                zorder=3,
            )
        lim = max(
            float(np.abs(held[:, i]).max(initial=0.0)), float(np.abs(u[:, i]).max(initial=0.0))
        )
        lim = 1.15 * lim if lim > 0 else 1.0
        if cont is not None and float(np.abs(cont[:, i]).max(initial=0.0)) > lim:
            clipped_any = True
        ax.set_ylim(-lim, lim)
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.set_title(_agent_label(traj, i))
        if i + _grid(N)[1] >= N:  # bottom panel of its column
            ax.set_xlabel("time t [s]")
        ax.set_ylabel(f"{_INPUT_NAME[m].split(' (')[1][:-1]} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    note = " (continuous command beyond the axes not shown)" if clipped_any else ""
    fig.suptitle(title + note)
    return _save(fig, path)


def policy_figures(
    traj: Any, label: str, out_dir: str | Path, name: str | None = None
) -> list[str]:
    """Write the per-policy figures of one episode.

    Parameters
    ----------
    traj : flexmas_env.analysis.rollout.Trajectory
        The recorded episode.
    label : str
        File-name prefix (``<label>_<kind>.png``).
    out_dir : path
        Existing folder.
    name : str, optional
        The policy's name in the titles (default ``label``).

    Returns
    -------
    list of str
        The file names written (relative to ``out_dir``), in :data:`FIGURE_KINDS` order.
    """
    out = Path(out_dir)
    name = name or label
    files = []
    for kind in FIGURE_KINDS:
        path = out / f"{label}_{kind}.png"
        paper = PAPER_FIGURES[kind]
        if kind in ("tip", "angle"):
            what = "tip displacement $x_i(l)$" if kind == "tip" else r"hub angle $\theta_i$"
            _tracking(traj, f"{name}: {what} (cf. paper {paper})", path, kind)
        elif kind == "vibration":
            _vibration(traj, f"{name}: vibration $y_i(s,t)$ (cf. paper {paper})", path)
        else:
            m = int(kind[-1]) - 1
            if kind.startswith("constraint"):
                _constraint(
                    traj,
                    m,
                    f"{name}: output constraint of {_INPUT_NAME[m]} (cf. paper {paper})",
                    path,
                )
            elif kind.startswith("intervals"):
                _intervals(
                    traj,
                    m,
                    f"{name}: inter-event intervals of {_INPUT_NAME[m]} (cf. paper {paper})",
                    path,
                )
            else:
                _inputs(traj, m, f"{name}: {_INPUT_NAME[m]} (cf. paper {paper})", path)
        files.append(path.name)
    return files


#: (aggregate field(s), panel title, unit, scale factor) of the summary figure.
_SUMMARY_PANELS: tuple[tuple[tuple[str, ...], str, str, float], ...] = (
    (("iae_alpha1",), r"$\int|\alpha_1|dt$, mean over agents", "m s", 1.0),
    (("iae_alpha2",), r"$\int|\alpha_2|dt$, mean over agents", "rad s", 1.0),
    (
        ("settling_time_5pct", "settling_time_2pct"),
        "settling time, last agent\n(5 % solid, 2 % hatched)",
        "s",
        1.0,
    ),
    (("max_vibration_after_settling",), "max |y| after settling (5 %)", "m", 1.0),
    (("vibration_energy_integral",), r"$\int E_{vib}dt$, mean over agents", "J s", 1.0),
    (
        ("event_rate_input1", "event_rate_input2"),
        "max event rate\n(input 1 solid, input 2 hatched)",
        "%",
        100.0,
    ),
    (
        ("max_beta_ratio_input1", "max_beta_ratio_input2"),
        r"max $|\beta_m|/h_m$" + "\n(input 1 solid, input 2 hatched)",
        "-",
        1.0,
    ),
    (("return",), "episode return, mean over agents", "-", 1.0),
)


def summary_figure(policies: Sequence[Mapping[str, Any]], path: str | Path, title: str) -> Path:
    """The policies' key metrics side by side (mean over episodes of the aggregates).

    Parameters
    ----------
    policies : sequence of dict
        The ``policies`` entries of metrics.json (``name``, ``summary``).
    path : path
        Output PNG.
    title : str
        Figure title.
    """
    names = [p["name"] for p in policies]
    n = len(names)
    fig = _new((max(12.0, 2.0 + 1.4 * n * 4 / 2), 7.8))
    axes = fig.subplots(2, 4).ravel()
    colors = _colors(n)
    for ax, (keys, ttl, unit, fac) in zip(axes, _SUMMARY_PANELS, strict=True):
        width = 0.8 / len(keys)
        vals_all = []
        for j, key in enumerate(keys):
            for k, pol in enumerate(policies):
                v = pol["summary"][key].get("mean")
                x = k + (j - (len(keys) - 1) / 2) * width
                if v is None:
                    word = "never" if "settling" in key else "n/a"
                    ax.text(
                        x,
                        0.03,
                        word,
                        rotation=90,
                        ha="center",
                        va="bottom",
                        fontsize=8,
                        transform=ax.get_xaxis_transform(),
                    )
                    continue
                v = float(v) * fac
                vals_all.append(v)
                ax.bar(
                    x,
                    v,
                    width=width * 0.95,
                    color=colors[k],
                    alpha=1.0 if j == 0 else 0.55,
                    hatch=None if j == 0 else "//",
                    edgecolor="k",
                    lw=0.5,
                    label=names[k] if j == 0 else None,
                )
        pos = [v for v in vals_all if v > 0]
        if pos and len(pos) == len(vals_all) and max(pos) / min(pos) > 100:
            ax.set_yscale("log")
        ax.set_xlim(-0.6, n - 0.4)
        ax.set_xticks(range(n))
        ax.set_xticklabels(names, rotation=30, ha="right", fontsize=8)
        ax.set_title(ttl, fontsize=10)
        ax.set_ylabel(f"[{unit}]")
        ax.grid(alpha=0.3, axis="y")
    handles: list[Any] = []
    labels: list[str] = []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(n, 6), fontsize=9)
    fig.suptitle(title)
    return _save(fig, Path(path))


def table1_figure(table: Mapping[str, Any], path: str | Path) -> Path:
    """Bars of agent 1's events per trigger: the paper's Table 1 beside ours.

    Parameters
    ----------
    table : dict
        The table1.json document.
    path : path
        Output PNG.
    """
    fig = _new((11, 4.8))
    axes = fig.subplots(1, 2, sharey=False)
    rows = table["rows"]
    variants = list(table["variants"])
    series = ["paper", *variants]
    width = 0.8 / len(series)
    colors = ["0.35", "C0", "C2", "C1"]
    for m, ax in enumerate(axes):
        key = f"input{m + 1}"
        for j, ser in enumerate(series):
            vals = [r["paper"][key] if ser == "paper" else r["ours"][ser][key] for r in rows]
            xs = [k + (j - (len(series) - 1) / 2) * width for k in range(len(rows))]
            lab = "paper (20000 samples)" if ser == "paper" else f"ours, {ser}"
            bars = ax.bar(xs, vals, width=width * 0.95, color=colors[j % 4], label=lab)
            ax.bar_label(bars, fontsize=7, padding=1)
        ax.set_xticks(range(len(rows)))
        ax.set_xticklabels([r["label"] for r in rows])
        ax.set_ylabel("events of agent 1 [count]")
        ax.set_title(f"{_INPUT_NAME[m]}, {table['n_samples']} samples")
        ax.grid(alpha=0.3, axis="y")
        if all(
            (r["paper"][key] if ser == "paper" else r["ours"][ser][key]) > 0
            for r in rows
            for ser in series
        ):
            ax.set_yscale("log")
        top = max(
            (r["paper"][key] if ser == "paper" else r["ours"][ser][key])
            for r in rows
            for ser in series
        )
        ax.set_ylim(top=max(top, 1) * (2.0 if ax.get_yscale() == "log" else 1.15))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(series), fontsize=9)
    fig.suptitle("Table 1: events of agent 1 per trigger, the paper beside ours")
    return _save(fig, Path(path))
