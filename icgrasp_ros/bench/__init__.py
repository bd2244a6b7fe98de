"""Benchmarks that print figures (never timed assertions): the equivariant layer against e3nn
(``layers``, needs the ``bench`` extra), whole plans (``plan``), the executor (``sim``),
context transfer (``transfer``), view pairs on a table (``view_pairs``) and the loss a context
could remove (``context_loss``).
"""
