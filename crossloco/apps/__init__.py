"""Applications on top of the package: streaming control (``crossloco drive``) and its frame sources and command
sinks; experiments as data (``crossloco experiment run``): a file's runs trained side by side, evaluated and
recorded.
"""
