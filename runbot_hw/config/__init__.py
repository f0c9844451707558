"""Configuration: the run config file (``run_config``) and the files that ship with the package
and are named by bare names (``shipped_files``)."""
