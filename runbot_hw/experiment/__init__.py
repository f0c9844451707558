"""The paper's experiments on the simulated RunBot: ``trial`` (one simulated run), ``paper``
(training walks, Fig. 4, Exp. 1, Exp. 2, Fig. 9) and ``executors`` (a process pool or a Ray
cluster that runs the trials)."""
