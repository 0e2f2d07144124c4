"""How fast can this CPU run the RN50 image trunk at all? The ceiling under ``features build``.

    .venv/bin/python benchmarks/trunk_backends.py [--encoder clip-rn50] [--batch 32] [--threads 2]

Times one batch of 224x224 inputs (after a warm-up) through the trunk (stem + layer1..4,
``(B, 2048, 7, 7)``) with every CPU route we know of: PyTorch eager (contiguous and
channels_last, fp32 and bf16 autocast), TorchScript frozen + ``optimize_for_inference``
(conv-BN folding, oneDNN layouts) and, when ``onnxruntime`` is installed, ONNX Runtime fp32.
Prints the trunk's FLOPs per image (``torch.utils.flop_counter``), each route's images/s and the
GFLOP/s that implies, and the demo world's full build time at the best rate. Random-init
weights: the speed does not depend on the weight values.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from akgvp.encoders import create_encoder

DEMO_STATES = 22_128  # states of the demo world (akgvp scenes build --profile demo)


def rate(fn: Callable[[torch.Tensor], object], x: torch.Tensor, reps: int = 2) -> float:
    """Images/s of ``fn`` on batch ``x`` after one warm-up call."""
    with torch.inference_mode():
        fn(x)
        t = time.perf_counter()
        for _ in range(reps):
            fn(x)
    return reps * len(x) / (time.perf_counter() - t)


def torch_routes(body: torch.nn.Module, x: torch.Tensor) -> dict[str, Callable]:
    def bf16(m):
        def run(t):
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return m(t)
        return run

    with torch.no_grad():
        frozen = torch.jit.optimize_for_inference(torch.jit.freeze(torch.jit.trace(body, x[:2]).eval()))
    cl = copy.deepcopy(body).to(memory_format=torch.channels_last)
    to_cl = lambda t: t.contiguous(memory_format=torch.channels_last)  # noqa: E731
    return {
        "eager fp32 contiguous": body,
        "eager fp32 channels_last": lambda t: cl(to_cl(t)),
        "eager bf16 channels_last": bf16(lambda t: cl(to_cl(t))),
        "torchscript frozen fp32": frozen,
    }


def onnx_route(body: torch.nn.Module, x: torch.Tensor, threads: int, tmp: Path) -> Callable | None:
    try:
        import onnxruntime as ort
    except ImportError:
        print("onnxruntime fp32: skipped (pip install onnxruntime)")
        return None
    path = tmp / "trunk.onnx"
    torch.onnx.export(body, x[:1], path, input_names=["x"], output_names=["y"],
                      dynamic_axes={"x": {0: "b"}, "y": {0: "b"}}, dynamo=False)
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    return lambda t: sess.run(None, {"x": t.numpy()})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoder", default="clip-rn50", choices=("clip-rn50", "imagenet-rn50"))
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    body = create_encoder(args.encoder, "random-init").trunk.body.eval()
    x = torch.randn(args.batch, 3, 224, 224)
    with FlopCounterMode(display=False) as fc, torch.no_grad():
        body(x[:1])
    gflop = fc.get_total_flops() / 1e9
    print(f"trunk: {args.encoder}, batch {args.batch}, {args.threads} threads, {gflop:.2f} GFLOP per image")
    rates = {}
    with tempfile.TemporaryDirectory() as tmp:
        routes = torch_routes(body, x)
        ort_fn = onnx_route(body, x, args.threads, Path(tmp))
        if ort_fn is not None:
            routes["onnxruntime fp32"] = ort_fn
        for name, fn in routes.items():
            rates[name] = rate(fn, x)
            print(f"{name}: {rates[name]:.2f} images/s = {rates[name] * gflop:.1f} GFLOP/s")
    best = max(rates, key=rates.get)
    print(f"best: {best}; demo world ({DEMO_STATES:,} frames) at that rate: {DEMO_STATES / rates[best] / 60:.1f} min"
          f"; 30 min needs {DEMO_STATES / 1800:.1f} images/s = {DEMO_STATES / 1800 * gflop:.0f} GFLOP/s")


if __name__ == "__main__":
    main()
