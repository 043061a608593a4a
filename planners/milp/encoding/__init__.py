"""STL to mixed-integer rows: our strong encoding, stlpy's standard one and the big-M bounds.

May import: stljax.language only.
"""
