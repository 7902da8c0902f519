"""Unit conversions shared across the package.

The solver works in metres (heads, fluxes, depths); the environment, the schedulers, the
controllers and the reports speak millimetres of water. Every mm ↔ m conversion uses
:data:`MM_PER_M`.
"""

#: Millimetres per metre: ``depth_mm = depth_m * MM_PER_M``, ``depth_m = depth_mm / MM_PER_M``.
MM_PER_M = 1000.0
