"""Benchmarks that print figures (never timed assertions): the equivariant layer against e3nn
(``layers``, needs the ``bench`` extra), whole plans (``plan``), the executor (``sim``),
context transfer (``transfer``), view pairs on a table (``view_pairs``), the loss a context
could remove (``context_loss``), learned steering (``steering``), quality against speed by the
flow's sampler (``sampler``) and what each planner stage adds on a table (``stages``).
"""
