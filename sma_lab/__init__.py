"""sma-lab: models, estimators and controllers for a shape-memory-alloy spring actuator.

The course's package: notebooks import it and narrate. See README.md for the course map.
"""

__version__ = "0.1.0"
