"""The ``formation-opt`` command line."""
