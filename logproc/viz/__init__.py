"""Rerun logging for logproc: entity tree, logger, blueprint, rebuild from result files.

Import :class:`logproc.viz.log.RerunLogger` where needed; importing this package does not
import rerun.
"""
