"""aerohaptix: wearable vibrotactile collision feedback for UAV teleoperation.

Parts: :mod:`aerohaptix.protocol` (the vest's bytes), :mod:`aerohaptix.vest`
(layouts, the vest, transports), :mod:`aerohaptix.cbf` (MultiCBF and the global
CBF), :mod:`aerohaptix.sim` (tunnels, simulated operators, trials) and
:mod:`aerohaptix.layoutopt` (perceptual data and layout optimisation).
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
