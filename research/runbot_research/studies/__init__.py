"""One-off studies of the simulated RunBot, each run as ``python -m
runbot_research.studies.NAME`` (its docstring says what it measures and how to run it)."""
