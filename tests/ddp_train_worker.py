"""Run by tests/test_train.py under torchrun: trains on fake objects, rank 0 saves params."""

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from helpers.objects import fake_objects
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.train.loop import TrainConfig, train_polycepta

if __name__ == "__main__":
    out = Path(sys.argv[1])
    sampler = sys.argv[2]
    torch.manual_seed(0)
    model = Polycepta(PolyceptaConfig(identity_init=False))
    config = TrainConfig(epochs=1, sampler=sampler, batch_size=8, window=4, seed=3)
    train_polycepta(model, fake_objects(12, 12), [], config, out / "m.pt", progress=False)
    if int(__import__("os").environ.get("RANK", "0")) == 0:
        torch.save(model.state_dict(), out / "final.pt")
