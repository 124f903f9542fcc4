"""Whether a Polycepta state bank's appearance is a moving average in disguise.

The issue-25 check (docs/results.md, "What the memory is in tracking"): a memory gate that
hardly depends on its inputs keeps a fixed share of the old memory, so ``--cue polycepta``
on it is the ``reid`` cue's moving average, and the cue must say so.
"""

from __future__ import annotations

# A memory gate that moves less than this over every agreement and context is a fixed rate
# (the shipped gate of the agreement alone moves 0.021: the 0.95 average's tracks to 0.1 HOTA).
_FIXED_GATE_RANGE = 0.05
# ... and whose largest value is less than this many times its smallest: a small rate that a
# covered crop closes (0.047 -> 0.0001) moves little in absolute terms but is no fixed rate
# (the shipped gate: 1.6 times).
_FIXED_GATE_RATIO = 2.0


def moving_average_equivalent(bank) -> float | None:
    """The momentum of the moving average a polycepta cue on ``bank`` amounts to, or None.

    A memory cell read alone (``read="memory"``) whose gate hardly moves (less than
    _FIXED_GATE_RANGE and _FIXED_GATE_RATIO between agreement 0 and 1, the context clean or
    any one feature at 1)
    keeps a fixed share of the old memory: the ``reid`` cue's moving average at that
    momentum (the shipped gate of the agreement alone: 0.033 to 0.054, docs/results.md)."""
    import torch

    model = getattr(bank, "model", None)
    if model is None or not model.use_memory or getattr(bank, "read", None) != "memory":
        return None
    if model.gate_from_state:
        return None
    width = model.memory_gate.in_features - 1
    contexts = torch.cat([torch.zeros(1, width), torch.eye(width)])  # clean, each feature at 1
    inputs = torch.cat(
        [torch.cat([torch.full((len(contexts), 1), a), contexts], dim=1) for a in (0.0, 1.0)]
    )
    with torch.no_grad():
        gates = torch.sigmoid(model.memory_gate(inputs)).flatten()
    low, high = float(gates.min()), float(gates.max())
    if high - low >= _FIXED_GATE_RANGE or high >= _FIXED_GATE_RATIO * low:
        return None
    return 1.0 - float(gates.mean())
