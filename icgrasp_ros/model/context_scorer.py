"""A learned comparison of grasps with a context in ϕ's invariant feature space.

The features of a grasp are ϕ's joint-query features in the grasp's own frame (the context
encoder's input, paper eq. 2; ``raw_descriptors`` of ``GraspPolicy.grasp_queries`` or
``encode_context``), so a score is invariant to moving a scene together with its grasps, the
current one and each context entry's alike. ``ContextScorer`` standardises them, embeds them
with an MLP onto the unit sphere, and compares a query grasp with every context entry (both jaw
twins) by cosine similarity with a learned scale; the similarities are log-sum-exp pooled over
the entries and twins, centred over the query set and mapped affinely to a logit that the query
grasp hits the context's region. It reads ϕ as frozen: a scorer records the fingerprint of the
ϕ weights it was trained on, and ``check`` refuses a policy with other ones.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch
from torch import nn

FORMAT_VERSION = 1
KIND = "icgrasp_context_scorer"
PHI_PREFIXES = ("scene_encoder.", "gripper_encoder.")  # the weights ϕ's features depend on
MASKED = -1e4  # similarity logit of an unused context slot


def phi_fingerprint(policy) -> str:
    """SHA-1 of the ϕ weights (scene and gripper-scene encoders) of ``policy``, hashed as
    ``training.scorer.weights_fingerprint`` hashes its weights: name, then raw bytes, sorted."""
    h = hashlib.sha1()
    for name, t in sorted(policy.state_dict().items()):
        if name.startswith(PHI_PREFIXES):
            h.update(name.encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


class ContextScorer(nn.Module):
    """Hit logits of query grasps given context grasps, from their (D,) ϕ features."""

    def __init__(self, dim: int, hidden: int = 256, embed: int = 64, fingerprint: str = ""):
        super().__init__()
        self.dim, self.hidden, self.embed_dim = dim, hidden, embed
        self.fingerprint = fingerprint
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.net = nn.Sequential(
            nn.Linear(dim, hidden),
            nn.SiLU(),
            nn.Linear(hidden, hidden),
            nn.SiLU(),
            nn.Linear(hidden, embed),
        )
        self.log_scale = nn.Parameter(torch.tensor(2.3))  # cosine -> similarity logits
        self.log_pool = nn.Parameter(torch.tensor(0.0))  # log-sum-exp temperature
        self.a = nn.Parameter(torch.tensor(1.0))
        self.b = nn.Parameter(torch.tensor(-0.5))

    def standardise_on(self, features: torch.Tensor) -> None:
        """Set the standardisation to the mean and std of ``features`` (N, D)."""
        self.mean.copy_(features.mean(0))
        self.std.copy_(features.std(0) + 1e-4)

    def embed(self, features: torch.Tensor) -> torch.Tensor:
        """(..., D) features -> (..., embed) unit embeddings."""
        return nn.functional.normalize(self.net((features - self.mean) / self.std), dim=-1)

    def pooled(
        self, eq: torch.Tensor, ec: torch.Tensor, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(E, Q) log-sum-exp pooled similarity of query embeddings ``eq`` (E, Q, d) to context
        embeddings ``ec`` (E, M, d) (M: entries times twins), ``mask`` (E, M) the used slots."""
        s = torch.einsum("eqd,emd->eqm", eq, ec) * self.log_scale.exp()
        if mask is not None:
            s = s.masked_fill(~mask[:, None, :], MASKED)
        tau = self.log_pool.exp()
        return tau * torch.logsumexp(s / tau, dim=-1)

    def logits(
        self, eq: torch.Tensor, ec: torch.Tensor, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(E, Q) hit logits: the pooled similarity centred over each episode's Q queries, then
        a * (·) + b."""
        p = self.pooled(eq, ec, mask)
        return self.a * (p - p.mean(1, keepdim=True)) + self.b

    @torch.no_grad()
    def scores(self, query_features, context_features) -> np.ndarray:
        """(Q,) hit logits of Q query grasps (Q, D) against B context entries, (B, 2, D) with
        both jaw twins or (B, D); with no entry, all equal to b."""
        q = torch.as_tensor(np.asarray(query_features), dtype=torch.float32)
        c = torch.as_tensor(np.asarray(context_features), dtype=torch.float32)
        c = c.reshape(-1, self.dim)
        if not len(c) or not len(q):
            return np.full(len(q), float(self.b.detach()))
        return self.logits(self.embed(q)[None], self.embed(c)[None])[0].numpy()

    def check(self, policy) -> None:
        """ValueError unless ``policy``'s ϕ weights are the ones this scorer was trained on."""
        have = phi_fingerprint(policy)
        if have != self.fingerprint:
            raise ValueError(
                f"the context scorer was trained on ϕ weights {self.fingerprint[:12]}, the policy "
                f"has {have[:12]}: train one on this policy (icgrasp train-steering)"
            )

    def save(self, path: str | Path, meta: dict | None = None) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        blob = {
            "format": FORMAT_VERSION,
            "kind": KIND,
            "dims": [self.dim, self.hidden, self.embed_dim],
            "fingerprint": self.fingerprint,
            # the MLP's weights in half precision (a small file); the rest as it is
            "state_dict": {
                k: v.half() if k.startswith("net.") else v for k, v in self.state_dict().items()
            },
            "meta": meta or {},
        }
        tmp = path.with_suffix(path.suffix + ".tmp")
        torch.save(blob, tmp)
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> "ContextScorer":
        """A saved scorer; ValueError if ``path`` is not one (or another format)."""
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # torch raises many types for truncated or foreign files
            raise ValueError(f"{path}: not a readable context scorer ({err})") from err
        if not isinstance(blob, dict) or blob.get("kind") != KIND:
            raise ValueError(f"{path}: not a context scorer")
        if blob.get("format") != FORMAT_VERSION:
            raise ValueError(f"{path}: format {blob.get('format')}, this reads {FORMAT_VERSION}")
        dim, hidden, embed = blob["dims"]
        scorer = cls(dim, hidden, embed, blob["fingerprint"])
        scorer.load_state_dict({k: v.float() for k, v in blob["state_dict"].items()})
        scorer.meta = blob.get("meta", {})
        return scorer.eval()
