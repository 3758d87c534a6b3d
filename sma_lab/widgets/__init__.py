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
    matplotlib figure.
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
    _out: Any = None

    def __post_init__(self):
        for c in self.controls.values():
            c.observe(self._on_change, names="value")
        self.update()

    def values(self) -> dict:
        return {k: c.value for k, c in self.controls.items()}

    def update(self) -> dict:
        self.data = self.compute(**self.values())
        self.updates += 1
        if self._out is not None:
            self._render()
        return self.data

    def _on_change(self, _change):
        self.update()

    def _render(self):
        # Redraw into the Output area: works with the plain inline backend, no ipympl needed.
        import matplotlib.pyplot as plt
        from IPython.display import clear_output

        with self._out:
            clear_output(wait=True)
            self.fig = plt.figure(figsize=self.figsize)
            if self.draw is not None:
                self.draw(self.fig, self.data)
            plt.show()
            plt.close(self.fig)

    def show(self, figsize=(9, 4)) -> None:
        """Display the controls above the figure (in a notebook)."""
        import ipywidgets as w
        from IPython.display import display

        self.figsize = figsize
        self._out = w.Output()
        self._render()
        box = w.VBox([w.HBox(list(self.controls.values())), self._out])
        display(box)
