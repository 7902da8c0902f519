"""Soil-water physics: the batched, differentiable 1-D Richards solver and its pieces.

Modules: ``hydraulics`` (van Genuchten–Mualem θ(h), K(h), C(h)), ``uptake`` (stress factor
ρ(θ), root uptake), ``grid`` (nodes, θ_RZ and sensor weights), ``root_zone`` (θ(h) profiles,
layer means, θ_RZ), ``solver`` (``RichardsSolver``), ``tridiagonal`` (its linear solves),
``kernels`` (its compilable Newton kernels), ``column_integrator`` (the compiled CPU
integrator), ``reference`` (the NumPy/LSODA oracle), ``soils`` (the 12 USDA textures and the
bounds the solver is validated on), ``accuracy`` (the adaptive stepping's accuracy measure and
its stress scenarios) and ``units`` (``MM_PER_M``); ``scmarl bench solver`` lives in
``scmarl.bench``. The model is described in ``docs/physics.md``.
"""
