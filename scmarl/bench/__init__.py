"""The benchmarks behind ``scmarl bench``: the solver against LSODA (:mod:`scmarl.bench.solver`)
and the environment against the bare solver (:mod:`scmarl.bench.env`). Their defaults are in
:mod:`scmarl.bench.defaults`, which imports no torch (the flags of ``scmarl bench``)."""
