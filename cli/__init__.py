"""The ``crossloco`` command line (installed as ``crossloco.cli``)."""
