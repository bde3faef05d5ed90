"""The design package: pure math from an aircraft file to a controller file (Hu & Hu, 1985).

Modules, in pipeline order (:func:`design.pipeline.design_controller` runs them all):

* :mod:`design.files` — how every file a user writes is read: typed tables, unknown keys
  refused, one error shape (:class:`design.errors.FileError`), used by ``autopilot`` and ``hil`` too;
* :mod:`design.aircraft_file` — contract 1, the validated aircraft/design TOML;
* :mod:`design.polynomials` — the polynomial convention (highest power first) and helpers;
* :mod:`design.transfer` — ``G(s) = G0/Δ`` (23), ``adj G0``, ``det G0``;
* :mod:`design.decoupling` — the decoupler ``N`` (24) and channels (25);
* :mod:`design.channel` — per channel (6), (11), (7), (20);
* :mod:`design.statespace` — the minimal, balanced ``K(s) = N diag(a_i/c_i)``;
* :mod:`design.discretize` — Tustin and its inverse, ZOH of the plant;
* :mod:`design.verification` — closed-loop poles, decoupling, step/impulse metrics;
* :mod:`design.controller_file` — contract 2, the controller file (JSON, SHA-256);
* :mod:`design.prediction` — the linear sampled loop a flight should reproduce;
* :mod:`design.reference`, :mod:`design.report` — printed-vs-computed table and the report data.

Nothing here imports the other packages, does I/O outside the file modules
(:mod:`design.files` and the two contracts), prints, or keeps global state.
"""
