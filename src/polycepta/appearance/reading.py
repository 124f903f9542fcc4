"""How a tracker reads a memory cell's tracks after a gap (no torch: the command line's
options are built from it)."""

# What a memory cell's track expects after a gap: "memory", its memory M alone, or "readout",
# w_k X_hat + (1 - w_k) M (:meth:`Polycepta.read_memory`). The readout is fitted for
# appearance-only association and wins there; fused with motion in the tracker, the memory
# alone tracked better on the training halves (HOTA 42.3 against 40.6, 57 switches against
# 67; docs/results.md, "Reading the memory in tracking").
READS = ("memory", "readout")
DEFAULT_READ = "memory"
