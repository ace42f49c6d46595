"""How far training moved a network's encoder and core from its initial weights: per parameter group, the norm of
the change over the norm of the initial weights (weights only; biases start at 0).

    python lab/experiments/shape_readout/weight_change.py --json > docs/results/simcore_memory/weight_change.json

The offline runs of issue 31 step 2 (``runs/simcore_memory/NAME``, against ``frozen_fb3``, their shared initial
weights) and the objects-preset RL agents (``checkpoints/pending/KIND_cpu_distinct_objects_s0``, against
:func:`agents.probing.posthoc.untrained_like`).  Says whether an objective could have changed what the encoder
sees: a readout level with its initial weights means little if the weights did not move.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import safetensors.torch
import torch

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

OFFLINE = ["sc400_fb3_os16_hcd_cw10", "sc400_fb3_os16_hcd_cw10_td1", "sc400_fb3_os16_hcd_ow10", "sc400_fb3_td1",
           "sc1500_fb3", "cpca400_fb3", "sc400_fb3_os16_hcd_cw10_alr3",
           "sc400_fb3_os16_hcd_cw10_td1_alr3", "fr400_fb3_emb_cw10_alr3", "fr400_fb3_os16_cw10_alr3",
           "sc400_fb3_os16_hcd_cw10_alr3_flat", "fr400_fb3_emb_cw10_alr3_flat", "fr400_fb3_emb_cw10_ew30_alr3",
           "fr1500_fb3_emb_cw10_alr3", "fr3000_fb3_emb_cw10_alr3", "pre500_frozen_fb3"]  # fmt: skip
# a run's initial weights: frozen_fb3 (the pooled head, cpu_distinct) unless its name ends in _flat (cpu_small's)
RL = ["simcore", "lstm", "cpca"]
GROUPS = {"encoder convs": "encoder.convs.", "encoder fc": "encoder.fc.", "core": "core.lstm."}


def change(trained: dict[str, torch.Tensor], initial: dict[str, torch.Tensor]) -> dict[str, float]:
    """Per group: ||trained - initial|| / ||initial|| over the group's weight matrices (``weight`` names)."""
    out = {}
    for group, prefix in GROUPS.items():
        keys = [k for k in initial if prefix in k and k.rsplit(".", 1)[-1].startswith("weight")]
        num = sum(float((trained[k] - initial[k]).pow(2).sum()) for k in keys) ** 0.5
        den = sum(float(initial[k].pow(2).sum()) for k in keys) ** 0.5
        out[group] = round(num / den, 4)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.parse_args()
    from agents.loading import load_agent
    from agents.probing.posthoc import untrained_like

    result: dict[str, dict[str, float]] = {}
    runs = ROOT / "runs" / "simcore_memory"
    initials = {
        control: {
            k.removeprefix("agent."): v
            for k, v in safetensors.torch.load_file(runs / control / "model.safetensors").items()
        }
        for control in ("frozen_fb3", "frozen_fb3_flat")
    }
    for name in OFFLINE:
        initial = initials["frozen_fb3_flat" if name.endswith("_flat") else "frozen_fb3"]
        trained = {
            k.removeprefix("agent."): v
            for k, v in safetensors.torch.load_file(runs / name / "model.safetensors").items()
        }
        result[f"offline {name}"] = change(trained, initial)
    for kind in RL:
        folder = ROOT / "checkpoints" / "pending" / f"{kind}_cpu_distinct_objects_s0"
        trained = load_agent(folder).model.state_dict()
        result[f"RL {kind} (cpu_distinct_objects, 3M)"] = change(trained, untrained_like(folder).state_dict())
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
