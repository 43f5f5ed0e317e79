"""Applications on a trained policy: streaming control (``crossloco drive``) and its frame sources and command
sinks.
"""
