"""Batch verification: trajectory sources and files, the pipeline, verdicts, diagnostics and
reports.

May import: stljax.kernels, stljax.language and the root helpers; never a CLI.
"""
