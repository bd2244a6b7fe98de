"""The small policy the tests train and plan with (a few seconds on a CPU core)."""

from icgrasp_ros.model.policy import PolicyConfig

# as a training config's ``policy`` section (YAML-safe: lists, not tuples)
TINY = dict(
    channels=8,
    num_points=128,
    level_sizes=[32, 8],
    k_points=8,
    k_nodes=4,
    k_query=8,
    k_query_coarse=4,
    query_layers=1,
    heads=2,
)


def tiny_config(**changes) -> PolicyConfig:
    """``TINY`` as a ``PolicyConfig``, with ``changes`` applied."""
    fields = {**TINY, **changes}
    return PolicyConfig(**fields | {"level_sizes": tuple(fields["level_sizes"])})
