"""How each run's core LSTM keeps or overwrites its state: gate statistics on held-out explorer episodes.

``python -m lab.experiments.simcore_memory.gates runs/simcore_memory/frozen_fb3 runs/simcore_memory/sc400_fb3 ...``
(each a folder of ``lab.diagnostics.supervised`` with ``model.safetensors`` and ``result.json``; the test
episodes are read from ``runs/cache``).  Per layer: the mean forget and input gate over every step of the
first 64 test episodes, the input's share of the gates' pre-activation (norm of ``W_ih x`` against ``W_hh h``),
and the correlation of the final state with the state 10 steps earlier (how much of the state survives 10
steps), as JSON on stdout.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from agents.probing.evaluate import eval_seeds
from env.config import PRESETS as ENV_PRESETS
from lab.diagnostics import supervised
from lab.diagnostics.episodes import cached_episodes, time_major


@torch.no_grad()
def gates(folder: Path, episodes: int = 64) -> dict:
    cfg, model, env_cfg = supervised.load_network(folder)
    seeds = eval_seeds(cfg.seed, supervised.SUPERVISED_BLOCK + 1, cfg.test_episodes)
    test = cached_episodes("runs/cache", env_cfg, seeds, cfg.seed, visibility=True, object_maps=True)
    frames, prev_action, prev_reward, notdone, _ = time_major(test, np.arange(episodes))
    agent = model.agent
    x = agent.core_inputs(agent.encode(frames), prev_action, prev_reward, notdone)  # [T, B, I]
    lstm = agent.core.lstm
    out: dict = {}
    for layer in range(lstm.num_layers):
        w_ih, w_hh, b_ih, b_hh = lstm._flat_weights[4 * layer : 4 * layer + 4]
        h = torch.zeros(x.shape[1], lstm.hidden_size)
        c = torch.zeros_like(h)
        fs, is_, ratio, cs = [], [], [], []
        for t in range(x.shape[0]):
            a_in, a_rec = x[t] @ w_ih.T + b_ih, h @ w_hh.T + b_hh
            i, f, g, o = (a_in + a_rec).chunk(4, -1)
            i, f, g, o = torch.sigmoid(i), torch.sigmoid(f), torch.tanh(g), torch.sigmoid(o)
            c = f * c + i * g
            h = o * torch.tanh(c)
            fs.append(float(f.mean()))
            is_.append(float(i.mean()))
            ratio.append(float((x[t] @ w_ih.T).norm() / (h @ w_hh.T).norm().clamp(min=1e-9)))
            cs.append(c.clone())
        final, before = cs[-1], cs[-11]
        corr = torch.nn.functional.cosine_similarity(final - final.mean(0), before - before.mean(0), dim=1).mean()
        out[f"layer{layer}"] = {
            "forget_gate": round(float(np.mean(fs)), 4),
            "input_gate": round(float(np.mean(is_)), 4),
            "input_over_recurrent_norm": round(float(np.mean(ratio[1:])), 3),
            "cell_abs": round(float(final.abs().mean()), 4),
            "cell_cosine_final_vs_10_before": round(float(corr), 4),
        }
        x = torch.stack([s for s in _hidden_states(lstm, layer, x)])
    return out


def _hidden_states(lstm: torch.nn.LSTM, layer: int, x: torch.Tensor):
    """The layer's hidden states over ``x`` (the next layer's input)."""
    w_ih, w_hh, b_ih, b_hh = lstm._flat_weights[4 * layer : 4 * layer + 4]
    h = torch.zeros(x.shape[1], lstm.hidden_size)
    c = torch.zeros_like(h)
    for t in range(x.shape[0]):
        i, f, g, o = (x[t] @ w_ih.T + b_ih + h @ w_hh.T + b_hh).chunk(4, -1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        yield h


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="the core's gate statistics of offline runs")
    parser.add_argument("runs", nargs="+", help="run folders of lab.diagnostics.supervised")
    torch.set_num_threads(1)
    print(json.dumps({Path(f).name: gates(Path(f)) for f in parser.parse_args().runs}, indent=1))
    _ = ENV_PRESETS
