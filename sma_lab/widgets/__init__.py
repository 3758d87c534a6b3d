"""Widget panels for the notebooks.

A panel is two layers: a pure function from parameters to the data behind a figure (tested
directly), and a thin ipywidgets layer that calls it when a control moves and redraws. Tests
drive the widget objects themselves: set ``slider.value`` and check the data changed.

Each notebook's panels live in a submodule (thermal, hysteresis, ...); this module holds the
shared wiring.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Panel:
    """Controls + a pure compute function + a draw function.

    compute(**values) -> data (a dict of arrays/numbers); draw(fig, data) draws it on a fresh
    matplotlib figure; show() displays the controls and the figure, which is redrawn when a
    control moves.
    ``data`` always holds the result for the controls' current values, so a test can do
    ``panel.controls["eps"].value = 1e-2`` and read ``panel.data``.
    """

    controls: dict[str, Any]
    compute: Callable[..., dict]
    draw: Callable[[Any, dict], None] | None = None
    data: dict = field(default_factory=dict)
    fig: Any = None
    updates: int = 0
    figsize: tuple = (9, 4)
    _handle: Any = None

    def __post_init__(self):
        for c in self.controls.values():
            c.observe(self._on_change, names="value")
        self.update()

    def values(self) -> dict:
        return {k: c.value for k, c in self.controls.items()}

    def update(self) -> dict:
        self.data = self.compute(**self.values())
        self.updates += 1
        if self._handle is not None:
            self._handle.update(self.image())
        return self.data

    def _on_change(self, _change):
        self.update()

    def image(self):
        """The figure for the current data as a PNG image (IPython.display.Image)."""
        import io

        import matplotlib.pyplot as plt
        from IPython.display import Image

        self.fig = plt.figure(figsize=self.figsize)
        try:
            if self.draw is not None:
                self.draw(self.fig, self.data)
            buf = io.BytesIO()
            self.fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
        finally:
            plt.close(self.fig)
        return Image(data=buf.getvalue(), format="png")

    def show(self, figsize=None) -> None:
        """Display the controls, then the figure (in a notebook).

        ``figsize`` (width, height) [inches] replaces the panel's own (``Panel.figsize``, set by
        each panel's constructor); None keeps it.

        The figure is an ordinary image output updated in place through a display handle: it
        works with the plain inline backend, and a static copy of the notebook (nbconvert, the
        course site) keeps the figure of the initial values.
        """
        import ipywidgets as w
        from IPython.display import display

        if figsize is not None:
            self.figsize = figsize
        display(w.HBox(list(self.controls.values())))
        self._handle = display(self.image(), display_id=True)
