"""The paper's experiment at its own protocol: ``scmarl reproduce`` (docs/reproduction.md).

* :mod:`~scmarl.reproduction.protocol` — what is computed, every default named;
* :mod:`~scmarl.reproduction.pipeline` — the resumable parts (training, Tables 1–4, held-out
  and generated seasons, the oracle, the alignment experiments);
* :mod:`~scmarl.reproduction.seasons` — the seasons, batched and stored one per file;
* :mod:`~scmarl.reproduction.stats` — nested bootstrap intervals and verdicts;
* :mod:`~scmarl.reproduction.report` — ``results.json``, ``REPORT.md`` and the figures.
"""
