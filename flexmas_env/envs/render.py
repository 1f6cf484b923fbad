"""Rendering of ``flexmas_v0``: every beam on its hub, drawn with matplotlib.

One panel per agent: the hub (a circle at the origin), the rigid link at
angle ``theta`` (light grey), the beam drawn as
``s -> R(theta) [s, k y(s)]`` with its deflection ``y`` exaggerated by a factor
``k`` (``deflection_gain``, written in the figure title), the agent's reference
angle ``a_i theta_d`` as a dashed ray, and the two trigger events of the last
env step: the tip marker turns red when input 1 (tip force) transmitted, the
hub when input 2 (hub torque) did; the panel title counts the triggers so far.

matplotlib is imported lazily, inside the renderer, never at ``import
flexmas_env`` time. ``rgb_array`` uses a private Agg canvas (no pyplot, no
global state); ``human`` opens a pyplot window, and without a display (CI,
the Agg backend) it draws off-screen and shows nothing, without failing.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # matplotlib is imported lazily, at the first draw
    from matplotlib.backend_bases import FigureCanvasBase
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.text import Text

__all__ = ["BeamRenderer", "beam_points", "NON_INTERACTIVE_BACKENDS"]

#: Backends that cannot show a window: ``human`` mode draws off-screen there.
NON_INTERACTIVE_BACKENDS = frozenset(
    {
        "agg",
        "cairo",
        "pdf",
        "pgf",
        "ps",
        "svg",
        "template",
        "module://matplotlib_inline.backend_inline",
    }
)

_IDLE = "#1f77b4"
_FIRED = "#d62728"


def beam_points(
    s: np.ndarray, y: np.ndarray, theta: float, gain: float
) -> tuple[np.ndarray, np.ndarray]:
    """Plane coordinates of a beam: ``R(theta) [s, gain y]``, each of shape ``s.shape``."""
    c, sn = math.cos(theta), math.sin(theta)
    yy = gain * np.asarray(y, dtype=float)
    return s * c - yy * sn, s * sn + yy * c


class BeamRenderer:
    """Draws the network; one instance per environment.

    Parameters
    ----------
    names : sequence of str
        Agent names (panel titles).
    lengths : sequence of float
        Link lengths [m] (panel limits).
    references : sequence of float
        Reference angles ``a_i theta_d`` [rad].
    mode : str
        ``"rgb_array"`` or ``"human"``.
    deflection_gain : float
        Exaggeration of the drawn deflection.
    size : tuple of int
        Image size in pixels (width, height) for ``rgb_array``.
    """

    def __init__(
        self,
        names,
        lengths,
        references,
        mode: str = "rgb_array",
        deflection_gain: float = 3.0,
        size: tuple[int, int] = (720, 480),
    ) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"render_mode must be 'rgb_array' or 'human', got {mode!r}")
        self.names = tuple(names)
        self.lengths = np.asarray(lengths, dtype=float)
        self.references = np.asarray(references, dtype=float)
        self.mode = mode
        self.gain = float(deflection_gain)
        self.size = size
        self._fig: Figure | None = None
        self._canvas: FigureCanvasBase | None = None
        self._artists: list[dict] = []
        self._headless = True
        self._pyplot = False
        self._title: Text | None = None

    # ---------------------------------------------------------------- set-up
    @property
    def headless(self) -> bool:
        """True when ``human`` mode has no window to show (drawing happens off-screen)."""
        return self._headless

    @property
    def has_figure(self) -> bool:
        """Whether the figure exists (it is made at the first draw)."""
        return self._fig is not None

    def _make_figure(self) -> None:
        dpi = 100
        figsize = (self.size[0] / dpi, self.size[1] / dpi)
        if self.mode == "human":
            import matplotlib

            backend = str(matplotlib.get_backend()).lower()
            self._headless = backend in NON_INTERACTIVE_BACKENDS
            if not self._headless:
                try:
                    import matplotlib.pyplot as plt

                    plt.ion()
                    fig = plt.figure(figsize=figsize, dpi=dpi)  # a new figure per env
                    self._fig = fig
                    self._pyplot = True
                    manager = getattr(fig.canvas, "manager", None)
                    if manager is not None:
                        manager.set_window_title("flexmas_v0")
                    self._canvas = fig.canvas
                    # pyplot may have fallen back to Agg (no display behind the backend)
                    backend = str(matplotlib.get_backend()).lower()
                    self._headless = backend in NON_INTERACTIVE_BACKENDS
                except Exception as exc:  # no display behind an interactive backend
                    warnings.warn(
                        f"flexmas_v0: human rendering has no window ({exc}); drawing "
                        "off-screen instead",
                        stacklevel=3,
                    )
                    self._headless = True
                    self._fig = None
        if self._fig is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self._fig = Figure(figsize=figsize, dpi=dpi)
            self._canvas = FigureCanvasAgg(self._fig)
        self._build_axes(self._fig)

    def _build_axes(self, fig: Figure) -> None:
        n = len(self.names)
        cols = min(3, n)
        rows = int(math.ceil(n / cols))
        self._title = fig.suptitle("", fontsize=10)
        for i, name in enumerate(self.names):
            ax = fig.add_subplot(rows, cols, i + 1)
            L = 1.6 * self.lengths[i]  # room for a deflected tip (deflection x gain)
            ax.set_xlim(-L, L)
            ax.set_ylim(-L, L)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ref = self.references[i]
            ax.plot([0.0, L * math.cos(ref)], [0.0, L * math.sin(ref)], "--", color="0.5", lw=1.0)
            (rigid,) = ax.plot([], [], "-", color="0.8", lw=1.0)
            (beam,) = ax.plot([], [], "-", color="k", lw=2.0)
            (tip,) = ax.plot([], [], "o", ms=7, color=_IDLE)
            (hub,) = ax.plot([0.0], [0.0], "o", ms=9, color=_IDLE)
            title = ax.set_title(name, fontsize=7)
            self._artists.append(
                {"rigid": rigid, "beam": beam, "tip": tip, "hub": hub, "title": title}
            )
        fig.tight_layout(rect=(0, 0, 1, 0.94))

    # ------------------------------------------------------------------ draw
    def draw(
        self,
        profiles: Mapping[str, Mapping[str, np.ndarray | float]],
        triggered: np.ndarray,
        counts: np.ndarray,
        time: float,
    ) -> np.ndarray | None:
        """Draw the current state.

        Parameters
        ----------
        profiles : dict
            ``env.beam_profiles()``: per agent ``s``, ``y``, ``theta``.
        triggered : ndarray bool, shape (N, 2)
            Which inputs transmitted in the last env step.
        counts : ndarray int, shape (N, 2)
            Triggers so far.
        time : float
            Elapsed time [s].

        Returns
        -------
        ndarray uint8 (H, W, 3) in ``rgb_array`` mode, None in ``human`` mode.
        """
        if self._fig is None:
            self._make_figure()
        title, canvas = self._title, self._canvas
        assert title is not None and canvas is not None  # made with the figure
        title.set_text(
            f"t = {time:.3f} s   deflection x{self.gain:g}   "
            "red: trigger (tip = input 1, hub = input 2)"
        )
        for i, name in enumerate(self.names):
            p = profiles[name]
            art = self._artists[i]
            s = np.asarray(p["s"])
            x, y = beam_points(s, np.asarray(p["y"]), float(p["theta"]), self.gain)
            th = float(p["theta"])
            art["rigid"].set_data([0.0, s[-1] * math.cos(th)], [0.0, s[-1] * math.sin(th)])
            art["beam"].set_data(x, y)
            art["tip"].set_data([x[-1]], [y[-1]])
            art["tip"].set_color(_FIRED if triggered[i, 0] else _IDLE)
            art["hub"].set_color(_FIRED if triggered[i, 1] else _IDLE)
            stats = f"theta {float(p['theta']):+.3f} rad  triggers {counts[i, 0]} / {counts[i, 1]}"
            art["title"].set_text(f"{name}\n{stats}")
        if self.mode == "rgb_array":
            agg = self._agg(canvas)
            agg.draw()
            buf = np.asarray(agg.buffer_rgba())
            return np.ascontiguousarray(buf[..., :3])
        if self._headless:
            canvas.draw()
        else:
            import matplotlib.pyplot as plt

            canvas.draw_idle()
            plt.pause(1e-3)
        return None

    @staticmethod
    def _agg(canvas: FigureCanvasBase) -> FigureCanvasAgg:
        """``rgb_array``'s canvas: always the private Agg canvas (no pyplot in that mode)."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        assert isinstance(canvas, FigureCanvasAgg)
        return canvas

    def close(self) -> None:
        """Close the window (human mode) and drop the figure."""
        if self._fig is not None and self._pyplot:
            try:
                import matplotlib.pyplot as plt

                plt.close(self._fig)
            except Exception:  # closing must never fail
                pass
        self._fig = None
        self._canvas = None
        self._pyplot = False
        self._artists = []
