"""The paper's experiments and the course's studies: computations that return numbers and arrays
(no drawing), above the core and below the figures, widgets and reports.

- ``estimation``: Tables 3-4, Figures 10-11, the NEES/NIS check;
- ``identification``: the scaling valley, the spread of fits over seeds, the best operator weights
  a record allows;
- ``control``: the spread of the Table 5 comparison over noise seeds, one run twice with the
  plant nudged by a billionth of a degree (how much of one run is the draw), where each spring ends
  the top level, and how the paper's process noise lets a held spring creep (held_input_drift,
  with the SGPI smoothed to follow its mean, models.hysteresis.matched_eps), and which part of the
  paper-mode noise costs which controller (noise_parts), what a held level needs (held_level_limit),
  the hold against the move weight (hold_tradeoff) and the causal frontier (causal_frontier).
"""
