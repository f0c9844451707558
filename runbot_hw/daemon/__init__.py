"""The running controller: ``process`` (asyncio supervision of one run), ``control_loop`` (the
fixed-rate tick on its own thread), ``safety`` (what latches safe-off), ``realtime`` (scheduling
and memory locking), ``control_socket`` (the local socket and systemd's notify protocol),
``command_table`` (the run-time commands) and ``assembly`` (the pipeline and log metadata built
from a config, shared with the offline tools and the simulated trials)."""
