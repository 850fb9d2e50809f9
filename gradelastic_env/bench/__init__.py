"""The measurements the project reports (DESIGN.md §7): ``perf`` (simulator speed,
the paper's Table 1), ``throughput`` (env steps per second), ``accuracy`` (error
against run time, with the ``baselines``), ``stability`` (the stress sweep) and
``figures`` (mesh pictures). They may use both the simulator and the envs."""
