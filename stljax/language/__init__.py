"""The STL language: formula trees, the lexer and parser (both syntaxes), printing, regions and
horizons.

May import: stljax.errors, stljax.dtypes, stljax.types only.
"""
