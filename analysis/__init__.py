"""Closed-loop stability analysis of formation-opt scenarios.

Modules, one job each:

- :mod:`analysis.models`: python-control state-space models of the closed loops, built
  from a scenario's graph, gains, follower law and time step (continuous, and discrete
  exactly as :func:`formation_opt.control.dynamics.plant_step` integrates), also with delayed
  neighbour states and noisy positions;
- :mod:`analysis.modes`: the follower loops' poles from one small block per eigenvalue
  of a follower-sized matrix (exact; what makes large formations cheap);
- :mod:`analysis.responses`: step, DC and frequency responses with sparse matrices;
- :mod:`analysis.imperfect_sensing`: delay margin and noise gain of the discrete follower loops;
- :mod:`analysis.stability`: poles, damping, natural frequencies, settling times, the
  largest stable time step, the stabilising D, the leader-acceleration → formation-error
  gain, and the sensing figures above per loop;
- :mod:`analysis.preflight`: the one-line warnings ``formation-opt run`` prints before a
  run whose loops are unstable;
- :mod:`analysis.regions`: stability and damping over grids of (k_p, k_v) and dt;
- :mod:`analysis.compare`: heuristic vs optimised update rules from two simulation runs;
- :mod:`analysis.stability_figures`: the figures;
- :mod:`analysis.stability_report`: ``stability.json`` and ``stability.md``
  (:func:`analysis.stability_report.write_stability_report`).

Every model is written for one coordinate: x and y obey the same, decoupled equations,
so in the plane every pole occurs twice.
"""
