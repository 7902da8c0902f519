"""Kept for older imports: the seeded draws now live in :mod:`scmarl.rng`, their one home.

Import :func:`~scmarl.rng.rand`, :func:`~scmarl.rng.randn`, :func:`~scmarl.rng.randint` and
:func:`~scmarl.rng.standard_gamma` from :mod:`scmarl.rng`; nothing in the package imports this
module.
"""

from __future__ import annotations

from scmarl.rng import rand, randint, randn, standard_gamma

__all__ = ["rand", "randint", "randn", "standard_gamma"]
