"""The paper's cell and the memory cell (ours) made from one another, parameters shared."""

from __future__ import annotations

from polycepta.appearance.model import Polycepta, PolyceptaConfig


def without_memory(model: Polycepta) -> Polycepta:
    """The paper's cell inside a memory cell (the same H, D, W_proj; no memory), in eval mode.
    Its memory fields are the defaults, so a memory fitted over it again is today's memory."""
    defaults = PolyceptaConfig().to_dict()
    values = {k: defaults[k] if k.startswith("memory") else v
              for k, v in model.config.to_dict().items()}  # fmt: skip
    config = PolyceptaConfig(**values)
    paper = Polycepta(config)
    names = set(paper.state_dict())
    paper.load_state_dict({k: v for k, v in model.state_dict().items() if k in names})
    return paper.eval()


def with_memory(model: Polycepta, **memory_options) -> Polycepta:
    """A memory cell around a trained paper cell: its parameters copied, the memory at its
    initial gate and readout (``memory_options``: PolyceptaConfig fields of the memory)."""
    values = {**model.config.to_dict(), **memory_options, "memory": "gated"}
    cell = Polycepta(PolyceptaConfig(**values))
    try:
        missing, unexpected = cell.load_state_dict(model.state_dict(), strict=False)
    except RuntimeError as exc:  # shapes that differ
        raise ValueError(f"not a paper cell of this config: {str(exc).splitlines()[-1]}") from None
    if unexpected or any(not k.startswith("memory_") for k in missing):
        raise ValueError(f"not a paper cell: missing {missing}, unexpected {unexpected}")
    return cell
