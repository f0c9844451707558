"""The running controller: ``process`` (asyncio supervision of one run), ``control_loop`` (the
fixed-rate tick on its own thread), ``safety`` (what latches safe-off), ``realtime`` (scheduling
and memory locking), ``control_socket`` (the local socket and systemd's notify protocol),
``socket_access`` (who may reach the socket and what each peer may send), ``signals`` (stop
signals and the SIGUSR1 e-stop), ``command_table`` (the run-time commands) and ``assembly``
(the pipeline and log metadata built from a config, shared with the offline tools and the
simulated trials)."""
