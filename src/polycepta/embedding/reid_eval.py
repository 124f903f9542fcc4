"""Person re-identification scores of an embedding: CMC (Rank-k) and mAP.

The Market-1501 protocol (Zheng et al., ICCV 2015): each query is ranked against the gallery by
cosine similarity of L2-normalised embeddings, after removing the gallery images of the same
identity taken by the same camera (and distractors never count as matches). A query with no
remaining match is left out of both measures, as in the reference evaluation code.

Shapes: ``q`` queries, ``g`` gallery images, ``d`` embedding size.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from polycepta.embedding.crops import normalise
from polycepta.io.reid_folders import ReidImages, ReidSplit
from polycepta.structures import PolyceptaError
from polycepta.vectors import l2_normalise

RANKS = (1, 5, 10)
_EMBED_BATCH = 256  # crops per forward pass: bounds memory on large galleries
_QUERY_CHUNK = 512  # queries ranked at once: (chunk, g) similarity matrix in memory


@dataclass(frozen=True)
class ReidScores:
    """cmc: (R,) fraction of queries whose first match is within rank 1..R; mAP in [0, 1]."""

    cmc: np.ndarray
    mean_ap: float
    queries: int

    def rank(self, k: int) -> float:
        return float(self.cmc[min(k, len(self.cmc)) - 1])

    def as_dict(self) -> dict[str, float]:
        return {
            **{f"rank{k}": self.rank(k) for k in RANKS},
            "mAP": self.mean_ap,
            "queries": self.queries,
        }


def reid_scores(
    query: np.ndarray,
    query_person: np.ndarray,
    query_camera: np.ndarray,
    gallery: np.ndarray,
    gallery_person: np.ndarray,
    gallery_camera: np.ndarray,
    max_rank: int = 50,
) -> ReidScores:
    """Scores of query embeddings (q, d) against gallery embeddings (g, d)."""
    q_feat = l2_normalise(query, np.float32)
    g_feat = l2_normalise(gallery, np.float32)
    max_rank = min(max_rank, len(gallery))
    hits = np.zeros(max_rank)
    ap_sum, counted = 0.0, 0
    for start in range(0, len(q_feat), _QUERY_CHUNK):
        sim = q_feat[start : start + _QUERY_CHUNK] @ g_feat.T  # (chunk, g)
        order = np.argsort(-sim, axis=1, kind="stable")
        for row, ranking in enumerate(order):
            i = start + row
            person, camera = gallery_person[ranking], gallery_camera[ranking]
            removed = (person == query_person[i]) & (camera == query_camera[i])
            # Identity 0 is a distractor, no one: a distractor query has no true match.
            match = ((person == query_person[i]) & (person != 0))[~removed]
            if not match.any():
                continue
            first = int(np.argmax(match))
            if first < max_rank:
                hits[first:] += 1
            positions = np.flatnonzero(match) + 1  # 1-based ranks of the matches
            ap_sum += float(np.mean(np.arange(1, len(positions) + 1) / positions))
            counted += 1
    if counted == 0:
        raise PolyceptaError("no query has a match in the gallery from another camera")
    return ReidScores(hits / counted, ap_sum / counted, counted)


def embed_crops(
    model, crops: np.ndarray, progress: bool = False, desc: str = "embedding"
) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB crops -> (N, d) float32, batched, no gradients. ``model`` is a
    torch module (run in eval mode, then restored) or an embedder with ``embed_crops``."""
    is_module = isinstance(model, torch.nn.Module)
    was_training = is_module and model.training
    device = next(model.parameters(), torch.empty(0)).device if is_module else None
    if is_module:
        model.eval()
    parts = []
    with torch.inference_mode():
        for start in tqdm(
            range(0, len(crops), _EMBED_BATCH), desc=desc, unit="batch", disable=not progress
        ):
            batch = normalise(crops[start : start + _EMBED_BATCH], channels_last=is_module)
            if is_module:
                out = model(batch.to(device)).float().cpu().numpy()
            else:
                out = model.embed_crops(batch)
            parts.append(out)
    if is_module:
        model.train(was_training)
    return np.concatenate(parts) if parts else np.zeros((0, model.dim), np.float32)


def score_split(
    model,
    split: ReidSplit,
    query_crops: np.ndarray,
    gallery_crops: np.ndarray,
    progress: bool = False,
) -> ReidScores:
    """Embed a split's crops (N, H, W, 3) uint8 with ``model`` (see :func:`embed_crops`) and
    score them."""
    q = embed_crops(model, query_crops, progress, "query")
    g = embed_crops(model, gallery_crops, progress, "gallery")
    return reid_scores(
        q,
        split.query.person,
        split.query.camera,
        g,
        split.gallery.person,
        split.gallery.camera,
    )


def query_mask(images: ReidImages) -> np.ndarray:
    """(N,) bool: the first image (by name) of every identity in every camera is a query of
    a folder of held-out identities; the others form its gallery."""
    keys = images.person * 1000 + images.camera  # cameras are single digits in the names
    _, first = np.unique(keys, return_index=True)
    mask = np.zeros(len(images), dtype=bool)
    mask[first] = True
    return mask & (images.person > 0)


def query_gallery_split(images: ReidImages) -> ReidSplit:
    """Queries and gallery of one folder of held-out identities, see :func:`query_mask`."""
    mask = query_mask(images)
    return ReidSplit(images.subset(mask), images.subset(~mask))


def plot_cmc(path: Path, curves: dict[str, ReidScores], title: str = "CMC") -> Path:
    """CMC curves (Rank-k against k) of several embeddings, one line each, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for name, scores in curves.items():
        ranks = np.arange(1, len(scores.cmc) + 1)
        label = f"{name} (R1 {100 * scores.rank(1):.1f}%, mAP {100 * scores.mean_ap:.1f}%)"
        ax.plot(ranks, 100 * scores.cmc, label=label)
    ax.set(xlabel="rank k", ylabel="matches within rank k (%)", title=title, ylim=(0, 100))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
