"""The PyTorch peer of the `peer` bench: TOAD's search with the public reference's semantics.

`cargo xtask bench-latency` runs this script in target/torch-venv (PyTorch 2.15, the version
libtorch has) as a child of the `peer` bench (benches/peer.rs), which alternates one call of
the Rust optimiser with one call of this loop on the same TorchScript head, the same frames and
the same proposals, so both see the same machine load. The loop is written the way the public
TOAD code writes `cem_refine` (valeoai/TOAD, drivor_model.py): batched tensors, controls
(a, ω) from the proposals by finite differences, the midpoint unicycle rollout, clamping, the
squared-hinge comfort cost with nuPlan's limits, the anchor cost, top-E elites and the refit,
then the better of the mean and the base. Its scorer calls are the Rust optimiser's: K calls of
M samples per frame and one of (τ_mean, τ_base), batched over the B frames through the head's
`forward_frames` when it has one.

Protocol (one JSON object per line on stdin, one line back on stdout):
  {"cmd": "load", "module": path or null (a scorer that returns 0),
   "observation": [[shape, flat values], ...],
   "frames": [{"speed": v0, "proposals": [[x, y, θ] × 8] × n_p,
               "controls": [[a, ω] × 8] × n_p}, ...]}
      -> "ok <largest |rollout(controls) − proposals|> <FLOPs of one head call> × 4"
     (the FLOPs, by torch.utils.flop_counter, of one call on B × N trajectories for (B, N) =
      (1, 64), (16, 64), (1, 2), (16, 2); 0 for the zero scorer)
  {"cmd": "run", "k": K, "frames": B}  -> "<nanoseconds> <minor page faults>" of one search of
     the first B frames (the faults: pages this process had handed back to the OS, mapped in
     again during the search)
  {"cmd": "rate", "rows": R, "samples": n}  -> the machine's rate (G operations/s, 2 per
     multiply-add) of the int8 head's product, quantized::linear_with_input_q_dq_qweight_dq_
     output_fp32 (fixed input range, float32 out), on [R, 256] activations and a [1024, 256]
     int8 weight: the median of n timings (its roofline; the
     float32 and bf16 rates are measured on the Rust side). The bench asks for one timing
     between its head calls, so that a call and its roofline see the same load.
  {"cmd": "quit"}
The time is taken inside this process (perf_counter_ns around the search only), as the Rust side
times its own call.
"""

import json
import resource
import sys
import time
from typing import Dict, List, Tuple

import torch
from torch import Tensor

DT = 0.5
SAMPLES = 64  # M
ELITES = 8  # E
COMFORT_WEIGHT = 0.05  # λc (the reference's cem_comfort_weight)
ANCHOR_WEIGHT = 0.5  # λa (cem_anchor_weight)
INIT_STD_SCALE = 0.5
FLOOR = (0.1, 0.025)  # ε for (a, ω)
# nuPlan's comfort limits and the reference's clamp margin.
A_MAX, A_MIN, W_MAX = 2.40, -4.05, 0.95
LON_JERK, YAW_ACC, LAT_ACC, MAG_JERK = 4.13, 1.93, 4.89, 8.37
CLAMP_MARGIN = 1.5


def wrap(a: Tensor) -> Tensor:
    return torch.atan2(torch.sin(a), torch.cos(a))


def controls_of(poses: Tensor, v0: Tensor) -> Tensor:
    """[B, N, 8, 3] poses -> [B, N, 8, 2] controls (the reference's `_proposals_to_controls`)."""
    origin = torch.zeros_like(poses[..., :1, :])
    full = torch.cat([origin, poses], dim=-2)
    step = full[..., 1:, :] - full[..., :-1, :]
    v = step[..., 0:2].norm(dim=-1) / DT
    w = wrap(step[..., 2]) / DT
    prev = torch.cat([v0.reshape(-1, 1, 1).expand(v.shape[0], v.shape[1], 1), v[..., :-1]], -1)
    return torch.stack([(v - prev) / DT, w], dim=-1)


def clamp(u: Tensor) -> Tensor:
    a = u[..., 0].clamp(A_MIN * CLAMP_MARGIN, A_MAX * CLAMP_MARGIN)
    w = u[..., 1].clamp(-W_MAX * CLAMP_MARGIN, W_MAX * CLAMP_MARGIN)
    return torch.stack([a, w], dim=-1)


def rollout(u: Tensor, v0: Tensor) -> Tuple[Tensor, Tensor]:
    """[B, N, 8, 2] controls -> ([B, N, 8, 3] poses, [B, N, 8] end speeds): `_bicycle_rollout`."""
    v_start = v0.reshape(-1, 1, 1)
    v_end = (v_start + torch.cumsum(u[..., 0], -1) * DT).clamp(min=0.0)
    v_begin = torch.cat([v_start.expand(u.shape[0], u.shape[1], 1), v_end[..., :-1]], -1)
    th_end = torch.cumsum(u[..., 1], -1) * DT
    th_begin = torch.cat([torch.zeros_like(th_end[..., :1]), th_end[..., :-1]], -1)
    v_mid = 0.5 * (v_begin + v_end)
    th_mid = 0.5 * (th_begin + th_end)
    x = torch.cumsum(v_mid * torch.cos(th_mid) * DT, -1)
    y = torch.cumsum(v_mid * torch.sin(th_mid) * DT, -1)
    return torch.stack([x, y, th_end], -1), v_end


def comfort_cost(u: Tensor, v_end: Tensor, past: Tensor) -> Tensor:
    """Σ_t squared hinge violations of nuPlan's limits (`_direct_comfort_cost`): [B, N]."""
    b, n = u.shape[0], u.shape[1]
    a, w = u[..., 0], u[..., 1]
    past_a = past[:, 0].reshape(b, 1, 1).expand(b, n, 1)
    past_w = past[:, 1].reshape(b, 1, 1).expand(b, n, 1)
    lon_jerk = torch.diff(torch.cat([past_a, a], -1), dim=-1) / DT
    yaw_acc = torch.diff(torch.cat([past_w, w], -1), dim=-1) / DT
    lat_acc = v_end * w
    d_lat = torch.diff(torch.cat([torch.zeros_like(lat_acc[..., :1]), lat_acc], -1), dim=-1) / DT
    mag_jerk = torch.sqrt(lon_jerk ** 2 + d_lat ** 2 + 1e-8)
    r = torch.relu
    cost = (r(a - A_MAX) ** 2 + r(A_MIN - a) ** 2 + r(w.abs() - W_MAX) ** 2
            + r(lon_jerk.abs() - LON_JERK) ** 2 + r(yaw_acc.abs() - YAW_ACC) ** 2
            + r(lat_acc.abs() - LAT_ACC) ** 2 + r(mag_jerk - MAG_JERK) ** 2)
    return cost.sum(-1)


def linear_flops(x_shape, w_shape, *args, out_shape=None, **kwargs) -> int:
    """x·wᵀ (+ bias, activation): 2 FLOPs per multiply-add of [.., in] @ [out, in]ᵀ."""
    rows = 1
    for d in x_shape[:-1]:
        rows *= d
    return 2 * rows * w_shape[0] * w_shape[1]


def quantized_linear_ops(x_shape, packed, *args, out_shape=None, **kwargs) -> int:
    """A dynamically quantised product, quantized::linear_dynamic(x, packed weight): 2
    operations per multiply-add, as for float32 (the packed weight's shape comes from unpacking
    it)."""
    weight, _ = torch.ops.quantized.linear_unpack(packed)
    return linear_flops(x_shape, weight.shape)


def fixed_range_linear_ops(x_shape, x_scale, x_zero_point, packed, *args, out_shape=None,
                           **kwargs) -> int:
    """The int8 head's product, quantized::linear_with_input_q_dq_qweight_dq_output_fp32(x,
    scale, zero point, packed weight): counted as quantized_linear_ops."""
    return quantized_linear_ops(x_shape, packed)


INT8_PRODUCT = torch.ops.quantized.linear_with_input_q_dq_qweight_dq_output_fp32

# Products PyTorch's flop counter has no formula for: oneDNN's fused linear (the bf16 head), the
# int8 head's product on fixed input ranges, and the dynamically quantised linear.
UNCOUNTED = {}
for _op, _formula in ((torch.ops.mkldnn._linear_pointwise, linear_flops),
                      (INT8_PRODUCT, fixed_range_linear_ops),
                      (torch.ops.quantized.linear_dynamic, quantized_linear_ops)):
    UNCOUNTED[_op] = _formula
    UNCOUNTED[_op.default] = _formula


def timings(call, work: float, samples: int) -> List[float]:
    """`samples` timings (seconds per call) of enough calls of `call` for about 0.2 G of `work`
    each, after as many calls untimed: the Rust side's `Matmul` protocol. The untimed calls wake
    this process's threads and bring the weight back into cache after the other process ran."""
    repeats = max(int(0.2e9 / work), 3)
    for _ in range(repeats):
        call()
    times = []
    for _ in range(samples):
        start = time.perf_counter()
        for _ in range(repeats):
            call()
        times.append((time.perf_counter() - start) / repeats)
    return times


class Int8Product:
    """The int8 head's product (INT8_PRODUCT) on [rows, 256] @ an int8 [1024, 256]ᵀ with bias,
    at the shape of its MLP: activations rounded to uint8 on a fixed range (here their own),
    float32 out. Built once per row count; each timing warms up first (`timings`)."""

    def __init__(self, rows: int):
        gen = torch.Generator().manual_seed(rows)
        # A symmetric scale per output row on -63..63, as make_int8.py gives drivor_int8.pt's
        # layers (its WEIGHT_LEVELS).
        w = torch.randn(1024, 256, generator=gen)
        weight = torch.quantize_per_channel(w, w.abs().amax(dim=1).double() / 63,
                                            torch.zeros(1024, dtype=torch.long), 0, torch.qint8)
        self.packed = torch.ops.quantized.linear_prepack(weight, torch.randn(1024, generator=gen))
        self.x = torch.randn(rows, 256, generator=gen)
        lo, hi = min(float(self.x.min()), 0.0), max(float(self.x.max()), 0.0)
        self.scale = (hi - lo) / 255
        self.zero_point = int(round(-lo / self.scale))
        self.ops = 2.0 * rows * 256 * 1024

    def call(self) -> Tensor:
        with torch.no_grad():
            return INT8_PRODUCT(self.x, self.scale, self.zero_point, self.packed)

    def rate(self, samples: int) -> float:
        """G operations/s: the median of `samples` timings."""
        times = sorted(timings(self.call, self.ops, samples))
        return self.ops / times[len(times) // 2] * 1e-9


class ZeroHead:
    """A scorer that returns 0 (the search work alone), like toad's `ZeroScorer`."""

    def score(self, poses: Tensor) -> Tensor:
        return torch.zeros(poses.shape[0], poses.shape[1])

    def flops(self, frames: int, n: int) -> int:
        return 0


class Head:
    """A TorchScript head behind the scorer contract, scoring [B, N, 8, 3] in one call."""

    def __init__(self, path: str, observation: List[Tensor]):
        self.module = torch.jit.load(path).eval()
        self.batched = hasattr(self.module, "forward_frames")
        with torch.no_grad():
            f = self.module.encode(*observation)
        self.single = f if isinstance(f, tuple) else (f,)
        self.is_tuple = isinstance(f, tuple)
        # Every frame sees the same observation (as the Rust side's frames do); the features of
        # B frames are stacked once per B used.
        self.stacked: Dict[int, Tuple[Tensor, ...]] = {}

    def features(self, stacked: Tuple[Tensor, ...]):
        return stacked if self.is_tuple else stacked[0]

    def score(self, poses: Tensor) -> Tensor:
        b = poses.shape[0]
        if self.batched:
            if b not in self.stacked:
                self.stacked[b] = tuple(t.unsqueeze(0).expand(b, *t.shape).contiguous()
                                        for t in self.single)
            return self.module.forward_frames(self.features(self.stacked[b]), poses.float())
        one = self.features(self.single)
        return torch.stack([self.module.forward(one, poses[i].float()) for i in range(b)])

    def flops(self, frames: int, n: int) -> int:
        """PyTorch's own count of one scoring call's floating-point operations (2 per
        multiply-add) on `frames` × `n` trajectories."""
        from torch.utils.flop_counter import FlopCounterMode
        poses = torch.zeros(frames, n, 8, 3)
        poses[..., 0] = torch.linspace(0.5, 20.0, 8)
        with torch.no_grad(), FlopCounterMode(display=False, custom_mapping=UNCOUNTED) as counter:
            self.score(poses)
        return int(counter.get_total_flops())


def search(head, proposals: Tensor, v0: Tensor, past: Tensor, k: int,
           gen: torch.Generator) -> Tensor:
    """One search of B frames: [B, n_p, 8, 3] proposals, base = proposal 0 -> [B, 8, 3]."""
    b = proposals.shape[0]
    floor = torch.tensor(FLOOR)
    u_init = controls_of(proposals, v0)
    anchor = u_init[:, 0]  # the base's controls (the proposal the planner picked)
    mean = anchor.clone()
    std = torch.maximum(u_init.std(dim=1) * INIT_STD_SCALE, floor)
    for _ in range(k):
        eps = torch.randn(b, SAMPLES, 8, 2, generator=gen)
        u = clamp(mean.unsqueeze(1) + eps * std.unsqueeze(1))
        poses, v_end = rollout(u, v0)
        score = head.score(poses)
        j = (score - COMFORT_WEIGHT * comfort_cost(u, v_end, past)
             - ANCHOR_WEIGHT * ((u - anchor.unsqueeze(1)) ** 2).mean(dim=(-1, -2)))
        top = j.topk(ELITES, dim=1).indices
        elites = torch.gather(u, 1, top.reshape(b, ELITES, 1, 1).expand(b, ELITES, 8, 2))
        mean = elites.mean(dim=1)
        std = torch.maximum(elites.std(dim=1), floor)
    u_mean = clamp(mean)
    mean_poses, mean_v = rollout(u_mean.unsqueeze(1), v0)
    base_poses = proposals[:, :1]
    base_u = u_init[:, :1]
    _, base_v = rollout(base_u, v0)
    both = torch.cat([mean_poses, base_poses], dim=1)
    scores = head.score(both)
    value = scores - COMFORT_WEIGHT * torch.cat(
        [comfort_cost(u_mean.unsqueeze(1), mean_v, past), comfort_cost(base_u, base_v, past)], 1)
    return torch.where((value[:, 0] > value[:, 1]).reshape(b, 1, 1), mean_poses[:, 0],
                       base_poses[:, 0])


def main() -> None:
    import warnings
    warnings.filterwarnings("ignore", category=FutureWarning)  # torch.jit.load's deprecation
    torch.set_num_threads(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
    head = None
    proposals = v0 = past = None
    gen = torch.Generator().manual_seed(0)
    products: Dict[int, Int8Product] = {}
    for line in sys.stdin:
        msg = json.loads(line)
        if msg["cmd"] == "quit":
            break
        if msg["cmd"] == "load":
            observation = [torch.tensor(values, dtype=torch.float32).reshape(shape)
                           for shape, values in msg["observation"]]
            frames = msg["frames"]
            head = (ZeroHead() if msg["module"] is None
                    else Head(msg["module"], observation))
            proposals = torch.tensor([f["proposals"] for f in frames], dtype=torch.float32)
            v0 = torch.tensor([f["speed"] for f in frames], dtype=torch.float32)
            past = torch.zeros(len(frames), 2)
            # toad-kin's BM rolled the proposals out from these controls: the reference's rollout
            # must give them back (the same kinematics on both sides). Its inverse is not exact
            # (v_k = |Δxy|/dt is the step's mean speed, not its end speed), so only the rollout
            # is compared.
            controls = torch.tensor([f["controls"] for f in frames], dtype=torch.float32)
            again, _ = rollout(controls, v0)
            flops = [head.flops(b, n) for b, n in ((1, 64), (16, 64), (1, 2), (16, 2))]
            reply = f"ok {float((again - proposals).abs().max()):.6g} " + " ".join(map(str, flops))
        elif msg["cmd"] == "run":
            b = int(msg["frames"])
            with torch.no_grad():
                faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
                start = time.perf_counter_ns()
                out = search(head, proposals[:b], v0[:b], past[:b], int(msg["k"]), gen)
                elapsed = time.perf_counter_ns() - start
                faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
            if not bool(torch.isfinite(out).all()):
                raise SystemExit("the reference loop produced a non-finite trajectory")
            reply = f"{elapsed} {faults}"
        elif msg["cmd"] == "rate":
            rows = int(msg["rows"])
            if rows not in products:
                products[rows] = Int8Product(rows)
            reply = f"{products[rows].rate(int(msg.get('samples', 15))):.6g}"
        else:
            raise SystemExit(f"unknown command {msg['cmd']!r}")
        sys.stdout.write(reply + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
