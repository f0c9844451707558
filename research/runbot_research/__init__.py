"""How the simulated RunBot was fitted and studied: the fit against the paper's numbers, lean
maps, candidate sweeps, speed against slope, the learning studies, and the report that writes
docs/experiments.md. Imports runbot_hw; runbot_hw never imports this package. Its commands
join ``runbot experiment`` through the entry-point group ``runbot_hw.experiments``."""
