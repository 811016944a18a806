"""fpend: dynamics of pendulum chains with elastic, viscous, hereditary and fractional creep links."""

__version__ = "0.1.0"
