#!/usr/bin/python3
"""fibertune's pi0.5 train step against an eager PyTorch transcription of the same step.

The step, on both sides: random weights of the config's sizes (float32), a batch of random
images in [-1, 1] (every camera present), random prompt tokens (the first 3/4 valid), random
normalised actions; flow noise and a Beta(1.5, 1) time drawn per step; the joint prefix + suffix
pass; the MSE of v_t against noise - actions over every action dimension; backward; one AdamW
step (lr 1e-4). fibertune's side is `fibertune model bench --train-only` (its `train` row); the
eager side is tests/fixtures/models/pi05_reference.py, the independent implementation the
pi05-tiny parity fixture is computed with, in float32 and with torch's fused tanh-GELU (the
`gelu_pytorch_tanh` LeRobot's Gemma and SigLIP use) in place of its written-out formula.

fibertune adopts passive idle waits for libgomp and OpenBLAS (OMP_WAIT_POLICY=PASSIVE,
OPENBLAS_THREAD_TIMEOUT=4; src/nn/runtime.h), which PyTorch leaves at the libraries' spinning
defaults; the eager step is timed both ways, each in its own process (the libraries read the
variables as they load): "eager" as PyTorch runs by default, "eager+waits" with fibertune's
settings. All three run in turn, `--rounds` times, at the same thread count; each round is the
median of `--repeat` timed steps after one warm-up step. Printed: the median over rounds of each
and the ratios eager / fibertune (> 1: fibertune is faster).

  /usr/bin/python3 tools/fibertune/bench/pi05_eager.py --fibertune build/tools/fibertune/fibertune \
      [--config tools/fibertune/bench/pi05_mid.json] [--threads 2] [--batch 4] [--cameras 2] [--json OUT]

Needs PyTorch for python3 (Debian: python3-torch).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.nn.functional as F

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2] / "tests" / "fixtures" / "models"))
import pi05_reference as ref  # noqa: E402

ref.gelu_tanh = lambda x: F.gelu(x, approximate="tanh")


def eager_step_seconds(dims, batch, cameras, repeat):
    gen = torch.Generator().manual_seed(0)
    params = {k: v.requires_grad_(True) for k, v in ref.make_weights(gen, dims).items()}
    opt = torch.optim.AdamW(params.values(), lr=1e-4)
    length = dims.l_tok
    inp = {
        "images": torch.rand(batch, cameras, 3, dims.img, dims.img, generator=gen) * 2 - 1,
        "image_masks": torch.ones(batch, cameras, dtype=torch.bool),
        "tokens": torch.randint(1, dims.vocab, (batch, length), generator=gen),
        "token_masks": (torch.arange(length) < length * 3 // 4)[None].expand(batch, length).contiguous(),
    }
    actions = torch.randn(batch, dims.chunk, dims.adim, generator=gen)

    def step():
        noise = torch.randn(batch, dims.chunk, dims.adim, generator=gen)
        t = torch.rand(batch, generator=gen).pow(1 / 1.5) * 0.999 + 0.001
        x_t = t[:, None, None] * noise + (1 - t[:, None, None]) * actions
        prefix, valid = ref.embed_prefix(params, inp, dims)
        v_t, _ = ref.joint_forward(params, prefix, valid, x_t, t, dims)
        loss = (v_t - (noise - actions)).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    seconds = []
    for _ in range(repeat):
        start = time.perf_counter()
        step()
        seconds.append(time.perf_counter() - start)
    return statistics.median(seconds)


WAIT_POLICIES = {"OMP_WAIT_POLICY": "PASSIVE", "OPENBLAS_THREAD_TIMEOUT": "4"}


def environment(with_wait_policies):
    env = {k: v for k, v in os.environ.items() if k not in WAIT_POLICIES}
    if with_wait_policies:
        env.update(WAIT_POLICIES)
    return env


def eager_in_process(a, with_wait_policies):
    """The eager step timed in a fresh python3 (this script with --eager-only)."""
    out = subprocess.run([sys.executable, __file__, "--eager-only", "--fibertune", a.fibertune, "--config", a.config,
                          "--threads", str(a.threads), "--batch", str(a.batch), "--cameras", str(a.cameras),
                          "--repeat", str(a.repeat)],
                         check=True, capture_output=True, text=True, env=environment(with_wait_policies))
    return float(out.stdout.strip().splitlines()[-1])


def fibertune_step_seconds(a):
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.json"
        subprocess.run([a.fibertune, "--threads", str(a.threads), "model", "bench", "--config", a.config,
                        "--batch", str(a.batch), "--cameras", str(a.cameras), "--repeat", str(a.repeat),
                        "--train-only", "--json", str(out)], check=True, stdout=subprocess.DEVNULL,
                       env=environment(False))
        rows = json.loads(out.read_text())["rows"]
        return next(r["median_s"] for r in rows if r["name"] == "train")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fibertune", required=True, help="the fibertune executable")
    p.add_argument("--config", default=str(HERE / "pi05_mid.json"), help="config JSON (every dimension)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--cameras", type=int, default=2)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--json", help="also write the results here")
    p.add_argument("--eager-only", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    config = json.loads(Path(a.config).read_text())
    dims = ref.Dims.from_config(config)
    if a.eager_only:
        print(eager_step_seconds(dims, a.batch, a.cameras, a.repeat))
        return
    times = {"eager": [], "eager+waits": [], "fibertune": []}
    for r in range(a.rounds):
        times["eager"].append(eager_in_process(a, False))
        times["eager+waits"].append(eager_in_process(a, True))
        times["fibertune"].append(fibertune_step_seconds(a))
        print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1] * 1e3:.1f} ms" for k, v in times.items()), flush=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"pi0.5 train step, {config.get('name', a.config)}, batch {a.batch}, {a.cameras} cameras, "
          f"{a.threads} threads, torch {torch.__version__}: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in med.items()))
    print(f"ratio eager / fibertune {med['eager'] / med['fibertune']:.2f}; "
          f"eager+waits / fibertune {med['eager+waits'] / med['fibertune']:.2f}")
    if a.json:
        result = {"config": config, "batch": a.batch, "cameras": a.cameras, "threads": a.threads,
                  "repeat": a.repeat, "torch": torch.__version__, "seconds": times, "median_s": med,
                  "ratio_eager": med["eager"] / med["fibertune"],
                  "ratio_eager_with_waits": med["eager+waits"] / med["fibertune"]}
        Path(a.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
