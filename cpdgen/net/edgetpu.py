"""Edge TPU readiness check of a ``.tflite`` file, without the Edge TPU compiler.

``edgetpu_compiler`` and ``libedgetpu`` come only from Google's apt repository, so this module reads the flatbuffer
itself (the schema that ships in ``ai_edge_litert`` / ``tensorflow``: ``schema_py_generated``) and applies the
Edge TPU's documented rules (Coral's "TensorFlow models on the Edge TPU" page, older compiler's op table):

* one subgraph; static shapes (no -1 in any ``shape_signature``);
* every op in a supported list, with its documented constraints (e.g. StridedSlice strides of 1, Softmax 1-D up to
  16000 elements, Mean / Pad on x and y only, no dilated depthwise convolution, no fused activation on pooling);
* 8-bit quantization: every activation tensor int8/uint8, constants int8/uint8 or int32 (biases, shapes);
* activation tensors with at most 3 non-trivial (> 1) dimensions;
* constant data inline in the flatbuffer (``Buffer.offset`` unused: the compiler predates external buffers);
* constants within ~8 MB of on-chip SRAM (beyond it the parameters stream from host memory: slower, not a
  fallback).

Partitioning as the compiler does it: ops are mapped in execution order up to the first unsupported one; that op and
every later one run on the CPU. A leading QUANTIZE from a float graph input and a trailing DEQUANTIZE to a float
graph output are the float boundary: they run on the CPU by design and do not stop the mapping.

Limits (honest): the check cannot see the compiler's internal limits (e.g. reshapes or resizes it declines for
large tensors, memory layout failures), and op-version acceptance is compared with a table of the versions the
int8 kernels had when compiler 16 was released; the real compiler is authoritative. When ``edgetpu_compiler`` is on
PATH it is run and its log included; when ``libedgetpu.so.1`` loads, the model is invoked through the delegate.
"""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["SUPPORTED_OPS", "check_edgetpu", "report_markdown", "write_report"]

#: Ops the Edge TPU compiler maps, with the highest op version known to map (int8 kernels' versions).
SUPPORTED_OPS: dict[str, int] = {
    "ADD": 3,
    "AVERAGE_POOL_2D": 3,
    "CONCATENATION": 3,
    "CONV_2D": 5,
    "DEPTHWISE_CONV_2D": 6,
    "FULLY_CONNECTED": 9,
    "L2_NORMALIZATION": 2,
    "LOGISTIC": 3,
    "MAXIMUM": 4,
    "MAX_POOL_2D": 3,
    "MEAN": 3,
    "MINIMUM": 4,
    "MUL": 4,
    "PAD": 3,
    "RELU": 3,
    "RELU6": 3,
    "RELU_N1_TO_1": 2,
    "RESHAPE": 2,
    "RESIZE_BILINEAR": 4,
    "RESIZE_NEAREST_NEIGHBOR": 4,
    "SLICE": 4,
    "SOFTMAX": 3,
    "SPACE_TO_DEPTH": 2,
    "SPLIT": 4,
    "SQUEEZE": 2,
    "STRIDED_SLICE": 5,
    "SUB": 3,
    "TANH": 3,
}
BOUNDARY_OPS = ("QUANTIZE", "DEQUANTIZE")
SRAM_BYTES = 8 * 1024 * 1024
_QUANT = {"INT8", "UINT8"}


def _schema() -> Any:
    try:
        from ai_edge_litert import schema_py_generated as s
    except ImportError:  # pragma: no cover - tensorflow's copy
        from tensorflow.lite.python import schema_py_generated as s
    return s


def _names(cls: Any) -> dict[int, str]:
    return {v: k for k, v in vars(cls).items() if not k.startswith("_") and isinstance(v, int)}


def _dec(x: Any) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def _parse(buf: bytes) -> dict[str, Any]:
    s = _schema()
    model = s.ModelT.InitFromPackedBuf(bytearray(buf), 0)
    opnames, tnames = _names(s.BuiltinOperator), _names(s.TensorType)
    codes = []
    for oc in model.operatorCodes:
        code = max(int(oc.builtinCode or 0), int(oc.deprecatedBuiltinCode or 0))
        name = opnames.get(code, f"OP{code}")
        if name == "CUSTOM":
            name = f"CUSTOM:{_dec(oc.customCode)}"
        codes.append((name, int(oc.version or 1)))
    buffers = model.buffers or []
    subs = []
    for sg in model.subgraphs or []:
        tensors = []
        for t in sg.tensors or []:
            b = buffers[t.buffer] if t.buffer is not None and t.buffer < len(buffers) else None
            data = b.data if b is not None and b.data is not None else None
            offset = int(getattr(b, "offset", 0) or 0) if b is not None else 0
            size = int(getattr(b, "size", 0) or 0) if b is not None else 0
            shape = [int(v) for v in (t.shape if t.shape is not None else [])]
            sig = [int(v) for v in t.shapeSignature] if t.shapeSignature is not None else shape
            tensors.append(
                {
                    "name": _dec(t.name),
                    "type": tnames.get(t.type, str(t.type)),
                    "shape": shape,
                    "shape_signature": sig,
                    "const": (data is not None and len(data) > 0) or offset > 0,
                    "bytes": int(len(data)) if data is not None else size,
                    "external": offset > 0,
                    "quantized": t.quantization is not None and t.quantization.scale is not None,
                    "values": np.frombuffer(bytes(data), np.int32).tolist()
                    if data is not None and t.type == s.TensorType.INT32 and 0 < len(data) <= 64
                    else None,
                }
            )
        ops = []
        for op in sg.operators or []:
            name, version = codes[op.opcodeIndex]
            ops.append(
                {
                    "op": name,
                    "version": version,
                    "inputs": [int(i) for i in (op.inputs if op.inputs is not None else [])],
                    "outputs": [int(i) for i in (op.outputs if op.outputs is not None else [])],
                    "options": op.builtinOptions,
                }
            )
        subs.append(
            {
                "tensors": tensors,
                "ops": ops,
                "inputs": [int(i) for i in sg.inputs],
                "outputs": [int(i) for i in sg.outputs],
            }
        )
    return {"subgraphs": subs, "buffers": len(buffers)}


def _nontrivial(shape: list[int]) -> int:
    return sum(1 for d in shape if d > 1 or d < 0)


def _op_problems(op: dict[str, Any], T: list[dict[str, Any]]) -> list[str]:
    """Reasons an op (not a float-boundary op) would not map to the Edge TPU; empty if it would."""
    name, ver, opt = op["op"], op["version"], op["options"]
    why: list[str] = []
    if name not in SUPPORTED_OPS:
        return [f"{name} is not an Edge TPU op"]
    if ver > SUPPORTED_OPS[name]:
        why.append(f"{name} version {ver} newer than the compiler's ({SUPPORTED_OPS[name]})")
    for i in op["inputs"] + op["outputs"]:
        if i < 0:
            continue
        t = T[i]
        if t["const"]:
            if t["type"] not in _QUANT | {"INT32"}:
                why.append(f"constant tensor {t['name']} is {t['type']}")
            continue
        if t["type"] not in _QUANT:
            why.append(f"tensor {t['name']} is {t['type']} (not 8-bit quantized)")
        if any(d < 0 for d in t["shape_signature"]):
            why.append(f"tensor {t['name']} has a dynamic shape {t['shape_signature']}")
        if _nontrivial(t["shape"]) > 3:
            why.append(f"tensor {t['name']} has {_nontrivial(t['shape'])} non-trivial dims {t['shape']}")
    a = getattr(opt, "fusedActivationFunction", 0) or 0
    if name in ("AVERAGE_POOL_2D", "MAX_POOL_2D") and a:
        why.append("pooling with a fused activation")
    if name == "DEPTHWISE_CONV_2D" and ((opt.dilationHFactor or 1) > 1 or (opt.dilationWFactor or 1) > 1):
        why.append("dilated depthwise convolution")
    if name == "CONV_2D" and (opt.dilationHFactor or 1) != (opt.dilationWFactor or 1):
        why.append("different dilations in x and y")
    if name == "SOFTMAX":
        shp = T[op["inputs"][0]]["shape"]
        if _nontrivial(shp) > 1 or int(np.prod(shp)) > 16000:
            why.append(f"softmax on {shp} (1-D up to 16000 elements only)")
    if name == "STRIDED_SLICE":
        st = T[op["inputs"][3]]
        if not st["const"]:
            why.append("strides read from a non-constant tensor")
        elif st.get("values") is not None and any(v != 1 for v in st["values"]):
            why.append(f"strides {st['values']} (only 1 maps)")
    if name in ("MEAN", "PAD"):
        shp = T[op["inputs"][0]]["shape"]
        if len(shp) != 4:
            why.append(f"{name} on a rank-{len(shp)} tensor (x/y of NHWC only)")
    return why


def check_edgetpu(path: str | Path, run_compiler: bool = True, try_delegate: bool = True) -> dict[str, Any]:
    """Parse ``path`` and report what the Edge TPU compiler would map (see the module doc).

    Returns:
        A JSON-able dict: ``ok`` (no CPU fallback and no model-level problem), ``ops`` (per op: index, op, version,
        placement 'tpu' / 'cpu-boundary' / 'cpu-fallback', reasons), ``op_counts``, ``tensor_types``,
        ``first_unsupported``, ``model_problems``, ``constant_bytes``, ``fits_sram``, ``compiler``, ``delegate``.
    """
    path = Path(path)
    buf = path.read_bytes()
    m = _parse(buf)
    problems: list[str] = []
    if len(m["subgraphs"]) != 1:
        problems.append(f"{len(m['subgraphs'])} subgraphs (the Edge TPU needs one)")
    sg = m["subgraphs"][0]
    T = sg["tensors"]
    if any(t["external"] for t in T):
        problems.append("constant data stored outside the flatbuffer (Buffer.offset): the compiler cannot read it")
    for i in sg["inputs"] + sg["outputs"]:
        if any(d < 0 for d in T[i]["shape_signature"]):
            problems.append(f"graph tensor {T[i]['name']} has a dynamic shape {T[i]['shape_signature']}")
    graph_in, graph_out = set(sg["inputs"]), set(sg["outputs"])
    ops_out: list[dict[str, Any]] = []
    stopped_at: int | None = None
    n = len(sg["ops"])
    for k, op in enumerate(sg["ops"]):
        name = op["op"]
        boundary = (name == "QUANTIZE" and all(T[i]["type"] == "FLOAT32" and i in graph_in for i in op["inputs"])) or (
            name == "DEQUANTIZE" and all(T[o]["type"] == "FLOAT32" and o in graph_out for o in op["outputs"])
        )
        if boundary:
            place, why = "cpu-boundary", ["float model input/output: runs on the CPU by design"]
        else:
            why = _op_problems(op, T)
            if stopped_at is None and why:
                stopped_at = k
            if stopped_at is not None:
                place = "cpu-fallback"
                if not why:
                    why = [f"after the first unsupported op (#{stopped_at} {sg['ops'][stopped_at]['op']})"]
            else:
                place = "tpu"
        ops_out.append(
            {
                "index": k,
                "op": name,
                "version": op["version"],
                "placement": place,
                "reasons": why,
                "outputs": [
                    {"name": T[o]["name"], "type": T[o]["type"], "shape": T[o]["shape"]} for o in op["outputs"]
                ],
            }
        )
    counts: dict[str, dict[str, Any]] = {}
    for o in ops_out:
        c = counts.setdefault(o["op"], {"count": 0, "versions": set(), "placement": set()})
        c["count"] += 1
        c["versions"].add(o["version"])
        c["placement"].add(o["placement"])
    counts_j = {
        k: {"count": v["count"], "versions": sorted(v["versions"]), "placement": sorted(v["placement"])}
        for k, v in counts.items()
    }
    ttypes: dict[str, int] = {}
    for t in T:
        key = f"{t['type']}{' (const)' if t['const'] else ''}"
        ttypes[key] = ttypes.get(key, 0) + 1
    const_bytes = int(sum(t["bytes"] for t in T if t["const"]))
    fallback = [o for o in ops_out if o["placement"] == "cpu-fallback"]
    rep: dict[str, Any] = {
        "file": str(path),
        "file_bytes": len(buf),
        "subgraphs": len(m["subgraphs"]),
        "n_ops": n,
        "n_tpu": sum(o["placement"] == "tpu" for o in ops_out),
        "n_cpu_boundary": sum(o["placement"] == "cpu-boundary" for o in ops_out),
        "n_cpu_fallback": len(fallback),
        "first_unsupported": None
        if stopped_at is None
        else {"index": stopped_at, "op": ops_out[stopped_at]["op"], "reasons": ops_out[stopped_at]["reasons"]},
        "model_problems": problems,
        "op_counts": counts_j,
        "tensor_types": ttypes,
        "constant_bytes": const_bytes,
        "sram_bytes": SRAM_BYTES,
        "fits_sram": const_bytes <= SRAM_BYTES,
        "ops": ops_out,
        "compiler": _run_compiler(path) if run_compiler else {"available": False, "skipped": True},
        "delegate": _try_delegate(path) if try_delegate else {"available": False, "skipped": True},
    }
    rep["ok"] = not fallback and not problems
    return rep


def _run_compiler(path: Path) -> dict[str, Any]:
    exe = shutil.which("edgetpu_compiler")
    if exe is None:
        return {"available": False, "note": "edgetpu_compiler not on PATH (only in Google's apt repository)"}
    with tempfile.TemporaryDirectory() as d:
        p = subprocess.run([exe, "-s", "-o", d, str(path)], capture_output=True, text=True, timeout=600)
        out = sorted(Path(d).glob("*_edgetpu.tflite"))
        res = {"available": True, "returncode": p.returncode, "log": p.stdout + p.stderr}
        if out:
            dest = path.with_name(path.stem + "_edgetpu.tflite")
            shutil.copyfile(out[0], dest)
            res["output"] = str(dest)
        return res


def _try_delegate(path: Path) -> dict[str, Any]:
    import ctypes

    try:
        ctypes.CDLL("libedgetpu.so.1")
    except OSError:
        return {"available": False, "note": "libedgetpu.so.1 not loadable (not installed)"}
    try:
        from ai_edge_litert.interpreter import load_delegate

        dele = load_delegate("libedgetpu.so.1")
    except (ValueError, OSError, RuntimeError) as e:
        return {"available": False, "note": f"libedgetpu.so.1 not loadable ({type(e).__name__})"}
    compiled = path.with_name(path.stem + "_edgetpu.tflite")
    target = compiled if compiled.is_file() else path
    try:
        from .export import TFLiteModel

        m = TFLiteModel(target, delegate=dele)
        x = np.zeros([int(v) for v in m.inp["shape"]], np.float32)
        ms = m.latency_ms(x, repeats=10)
        return {"available": True, "model": str(target), "latency_ms": ms}
    except Exception as e:  # noqa: BLE001 - report any delegate failure
        return {"available": True, "error": f"{type(e).__name__}: {e}"}


def report_markdown(reports: dict[str, dict[str, Any]]) -> str:
    """Markdown summary of several check_edgetpu reports (name -> report)."""
    lines = [
        "# Edge TPU readiness",
        "",
        "Static check of the flatbuffers against the Edge TPU's documented rules (no `edgetpu_compiler` run unless",
        "noted). QUANTIZE/DEQUANTIZE at the float input/output stay on the CPU by design.",
        "",
        "| model | ops | TPU | CPU boundary | CPU fallback | first unsupported | constants | fits 8 MB | compiler |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in reports.items():
        fu = r["first_unsupported"]
        fu_s = "none" if fu is None else f"#{fu['index']} {fu['op']}: {'; '.join(fu['reasons'])}"
        comp = "ran" if r["compiler"].get("available") else "not available"
        lines.append(
            f"| {name} | {r['n_ops']} | {r['n_tpu']} | {r['n_cpu_boundary']} | {r['n_cpu_fallback']} | {fu_s} | "
            f"{r['constant_bytes'] / 1024:.0f} KiB | {'yes' if r['fits_sram'] else 'no (streams)'} | {comp} |"
        )
    for name, r in reports.items():
        lines += ["", f"## {name}", "", f"File `{Path(r['file']).name}`, {r['file_bytes'] / 1024:.0f} KiB.", ""]
        if r["model_problems"]:
            lines += ["Model-level problems: " + "; ".join(r["model_problems"]), ""]
        lines += ["| op | count | versions | placement |", "|---|---|---|---|"]
        for op, c in r["op_counts"].items():
            lines.append(
                f"| {op} | {c['count']} | {', '.join(map(str, c['versions']))} | {', '.join(c['placement'])} |"
            )
        lines += ["", "Tensor types: " + ", ".join(f"{k}: {v}" for k, v in r["tensor_types"].items())]
        if r["compiler"].get("available"):
            lines += ["", "```", r["compiler"].get("log", ""), "```"]
        d = r["delegate"]
        lines += ["", f"Edge TPU delegate: {d.get('note') or d.get('error') or d.get('latency_ms')}"]
    return "\n".join(lines) + "\n"


def write_report(reports: dict[str, dict[str, Any]], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``edgetpu_report.json`` and ``edgetpu_report.md`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pj, pm = out / "edgetpu_report.json", out / "edgetpu_report.md"
    pj.write_text(json.dumps(reports, indent=1, default=str))
    pm.write_text(report_markdown(reports))
    return pj, pm
