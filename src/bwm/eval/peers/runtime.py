"""A released ONNX policy opened for a batch of environments.

holosoma's networks declare batch 1 on every input and output. Their graphs never depend on the
batch size (linear layers, elementwise ops, a gather of the embedded clip), so the leading
dimension is renamed to a symbolic one before the session is built: one call then serves all B
environments, which is several times faster than B calls of batch 1
(`benchmarks/peers.py` measures it).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort


class BatchedOnnx:
    """An onnxruntime session whose inputs and outputs take any leading batch size."""

    def __init__(self, path: Path, threads: int = 1, dynamic_batch: bool = True) -> None:
        """Open `path`; `dynamic_batch=False` keeps the declared shapes (B calls of batch 1).

        One intra-op thread by default: the networks are small MLPs, latency-bound at the batch
        sizes of a CPU rollout, and a second thread only contends with the simulator.
        """
        import onnx

        proto = onnx.load(str(path))
        self.metadata = {p.key: json.loads(p.value) for p in proto.metadata_props}
        if dynamic_batch:
            for v in (*proto.graph.input, *proto.graph.output):
                v.type.tensor_type.shape.dim[0].dim_param = "batch"
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(
            proto.SerializeToString(), opts, providers=["CPUExecutionProvider"]
        )
        self.dynamic_batch = dynamic_batch
        self.input_names = tuple(i.name for i in self.session.get_inputs())
        self.output_names = tuple(o.name for o in self.session.get_outputs())

    def run(self, outputs: list[str], feed: dict[str, np.ndarray]) -> list[np.ndarray]:
        """Outputs (B, ...) for inputs (B, ...) float32."""
        if self.dynamic_batch:
            return self.session.run(outputs, feed)
        n = len(next(iter(feed.values())))
        rows = [
            self.session.run(outputs, {k: v[i : i + 1] for k, v in feed.items()}) for i in range(n)
        ]
        return [np.concatenate([r[j] for r in rows]) for j in range(len(outputs))]
