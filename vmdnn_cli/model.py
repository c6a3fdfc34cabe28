"""The VMDNN network (paper §III-E, equations 1-4; sizes §IV-B), in torch only.

    >>> from vmdnn_cli.model import VMDNN
    >>> from vmdnn_cli.model_config import get_condition
    >>> model = VMDNN(get_condition("mstnn-slow"))
    >>> log_probs = model(images)                 # (B, T, 1, 48, 64) in [-1, 1] -> (B, T, 11, 10)
    >>> state = model.init_state(B)               # closed loop, one step at a time:
    >>> log_probs_t, state, acts = model.step(image_t, state)   # (B, 1, 48, 64) -> (B, 11, 10)

Every layer is a leaky integrator u <- (1 - 1/tau) u + (1/tau) (input + b) with activation
y = 1.7159 tanh(2u/3), and M_O is a softmax per group of 10; states start at zero. The two modes
compute the same numbers. `forward` is the fast one for training on the CPU: V_F, V_S and PFC's
kernel over V_S are feed-forward in time, so their convolutions run on all B*T frames in one call
(V_S's and PFC's as matrix products) and their leaky integration is one (T, T) matrix product; only
PFC / M_S / M_F loop over t, in `RecurrentScan`, whose backward pass is written out.
`GestureClassifier` is the pretraining network (a) of §III-F; it shares the model's V_F / V_S /
PFC kernels and keeps its softmax head apart.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from vmdnn_cli.model_config import ModelConfig

VISION_PREFIXES = ("vf.", "vs.", "pfc_from_vs.")  # the visual pathway V_I -> PFC (§III-F)


def act(u: torch.Tensor) -> torch.Tensor:
    """Eq. 2 / 4: y = 1.7159 tanh(2u / 3) (LeCun's scaled tanh)."""
    return 1.7159 * torch.tanh(u * (2.0 / 3.0))


def leaky(u: torch.Tensor, x: torch.Tensor, tau: float) -> torch.Tensor:
    """Eq. 1 / 3, one step: (1 - 1/tau) u + (1/tau) x, where x already holds input + bias."""
    return torch.lerp(u, x, 1.0 / tau)


def leaky_scan(x: torch.Tensor, tau: float) -> torch.Tensor:
    """Eq. 1 over a whole sequence from u = 0: x (B, T, ...) -> u (B, T, ...).

    Closed form u_t = sum_{s<=t} (1/tau) (1 - 1/tau)^(t-s) x_s, a (T, T) lower-triangular matmul.
    """
    if tau == 1:
        return x
    B, T = x.shape[:2]
    t = torch.arange(T, device=x.device, dtype=torch.float64)
    lag = t[:, None] - t[None, :]  # (T, T)
    decay = torch.where(lag >= 0, (1.0 - 1.0 / tau) ** lag.clamp(min=0) / tau, 0.0).to(x.dtype)
    return (decay @ x.reshape(B, T, -1)).reshape(x.shape)  # (T, T) @ (B, T, N)


def conv_matrix_index(c_in: int, h: int, w: int, c_out: int, k: int, stride: int) -> torch.Tensor:
    """Where each entry of a k x k convolution's kernel lands in the same convolution written as one
    matrix (c_out * h_out * w_out, c_in * h * w) over the flattened map: a flat index into the kernel
    (c_out, c_in, k, k), and c_out * c_in * k * k (a zero appended to it) where no kernel tap is."""
    h_out, w_out = (h - k) // stride + 1, (w - k) // stride + 1
    o, i, j, ci, ky, kx = torch.meshgrid(
        *(torch.arange(n) for n in (c_out, h_out, w_out, c_in, k, k)), indexing="ij"
    )
    rows = (o * h_out + i) * w_out + j
    cols = (ci * h + stride * i + ky) * w + stride * j + kx
    index = torch.full((c_out * h_out * w_out, c_in * h * w), c_out * c_in * k * k, dtype=torch.long)
    index[rows.flatten(), cols.flatten()] = (((o * c_in + ci) * k + ky) * k + kx).flatten()
    return index


class RecurrentScan(torch.autograd.Function):
    """The loop of `VMDNN.recurrent` with its backward pass (BPTT) written out by hand.

    Forward: for t = 1..T, with z(0) = 0 and the states p (PFC, P units) and m (M_S and M_F) at zero,
        r = x_t + z(t-1) W;   p <- lerp(p, r[:P], a) + kick_t;   m <- lerp(m, r[P:] + tanh(p) V, rate)
        z(t) = [tanh(p), tanh(m)]
    and it returns z (T, B, P + M). Backward runs the steps in reverse with the chain rule (the
    states' gradients pass back through the leak, times 1 - a and 1 - rate a step) and forms each
    weight's gradient with one matrix product over all steps. Autograd through the same loop
    records ~10 small ops a step and, with conv2d for V_S, made a training batch take about twice as
    long on the CPU (`python bench/bench_train.py`, "autograd loop"). test_model.py checks the
    gradients against autograd through `step` and against finite differences.
    """

    @staticmethod
    def forward(ctx, x, w_rec, w_pfc_m, rate_m, a: float, kicks):
        T, B, N = x.shape
        P = w_pfc_m.shape[0]
        z, p, m = x.new_zeros(B, N), x.new_zeros(B, P), x.new_zeros(B, N - P)
        zs = x.new_empty(T, B, N)
        for t in range(T):
            r = torch.addmm(x[t], z, w_rec)  # inputs into [PFC, M_S, M_F] at t
            p = torch.lerp(p, r[:, :P], a)
            if kicks is not None:
                p = p + kicks[t]
            z = zs[t]
            z_p = torch.tanh(p, out=z[:, :P])
            m = torch.lerp(m, torch.addmm(r[:, P:], z_p, w_pfc_m), rate_m)
            torch.tanh(m, out=z[:, P:])
        ctx.save_for_backward(zs, w_rec, w_pfc_m, rate_m)
        ctx.a, ctx.with_kicks = a, kicks is not None
        return zs

    @staticmethod
    def backward(ctx, g_z):
        zs, w_rec, w_pfc_m, rate_m = ctx.saved_tensors
        T, B, N = zs.shape
        P = w_pfc_m.shape[0]
        rate = torch.cat([rate_m.new_full((P,), ctx.a), rate_m])  # 1 / tau of [p, m]
        slope = 1 - zs * zs  # tanh' at every step, (T, B, N)
        # h(t): the gradient of the states [p, m](t); r's is rate * h, folded into the matrices
        w_back = rate[:, None] * w_rec.t()  # r(t + 1) -> z(t), (N, N)
        v_back = rate_m[:, None] * w_pfc_m.t()  # m's input -> tanh(p), (M, P)
        keep = 1 - rate  # what a state passes on through the leak in a step
        h = zs.new_empty(T + 1, B, N)
        h[T] = 0
        for t in range(T - 1, -1, -1):
            g = torch.addmm(g_z[t], h[t + 1], w_back)  # of z(t): its output and r(t + 1)
            later = h[t + 1] * keep  # what the states at t + 1 pass back to those at t
            h_m = torch.addcmul(later[:, P:], g[:, P:], slope[t, :, P:], out=h[t, :, P:])
            g[:, :P].addmm_(h_m, v_back)  # tanh(p)(t) also drives m(t)
            torch.addcmul(later[:, :P], g[:, :P], slope[t, :, :P], out=h[t, :, :P])
        g_r = h[:T] * rate  # of r at every step (= of x)
        z_prev = torch.cat([zs.new_zeros(1, B, N), zs[:-1]]).reshape(T * B, N)
        g_flat = g_r.reshape(T * B, N)
        g_w_rec = z_prev.t() @ g_flat
        g_w_pfc_m = zs[..., :P].reshape(T * B, P).t() @ g_flat[:, P:]
        g_kicks = h[:T, :, :P] if ctx.with_kicks and ctx.needs_input_grad[5] else None
        return g_r, g_w_rec, g_w_pfc_m, None, None, g_kicks


class State(NamedTuple):
    """Internal states u of every layer at t - 1 (activations are act(u), M_O is softmax(u))."""

    vf: torch.Tensor  # (B, 4, 11, 15)
    vs: torch.Tensor  # (B, 8, 3, 5)
    pfc: torch.Tensor  # (B, 20)
    ms: torch.Tensor  # (B, 30)
    mf: torch.Tensor  # (B, 50)
    mo: torch.Tensor  # (B, 110)


class VMDNN(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        c = cfg
        # MSTNN (eq. 1): kernels k and biases b of V_F and V_S
        self.vf = nn.Conv2d(1, c.vf_maps, c.vf_kernel, stride=c.vf_stride)  # V_I -> V_F
        self.vs = nn.Conv2d(c.vf_maps, c.vs_maps, c.vs_kernel, stride=c.vs_stride)  # V_F -> V_S
        # V_S's kernel as one matrix over the flattened V_F map (`vision`); derived, not saved
        vs_index = conv_matrix_index(c.vf_maps, *c.vf_shape, c.vs_maps, c.vs_kernel, c.vs_stride)
        self.register_buffer("vs_index", vs_index, persistent=False)
        # PFC (eq. 3): kernel over V_S(t) with b_pfc; weights from [PFC, M_S](t-1)
        self.pfc_from_vs = nn.Conv2d(c.vs_maps, c.pfc_units, tuple(c.pfc_kernel))
        self.pfc_rec = nn.Linear(c.pfc_units + c.ms_units, c.pfc_units, bias=False)
        # M_S (eq. 3): weights from PFC(t) with b_ms; weights from [M_S, M_F](t-1)
        self.ms_from_pfc = nn.Linear(c.pfc_units, c.ms_units)
        self.ms_rec = nn.Linear(c.ms_units + c.mf_units, c.ms_units, bias=False)
        # M_F (eq. 3): weights from [M_S, M_F](t-1) with b_mf
        self.mf_rec = nn.Linear(c.ms_units + c.mf_units, c.mf_units)
        # M_O (eq. 3-4): weights from M_F(t) with b_mo; softmax per group of n_refs
        self.mo = nn.Linear(c.mf_units, c.mo_units)

    # ---- the visual pathway, all frames at once ---------------------------------------------------

    def vision(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """V_I (B, T, 1, H, W) -> v_f (B, T, 4, 11, 15), v_s (B, T, 8, 3, 5), PFC's input (B, T, 20).

        The PFC input is the kernel over V_S(t) plus b_pfc (the feed-forward part of eq. 3).
        """
        c = self.cfg
        B, T = images.shape[:2]
        x = images.reshape(B * T, 1, c.image_height, c.image_width)  # (B*T, 1, 48, 64)
        vf_u = leaky_scan(self.vf(x).reshape(B, T, c.vf_maps, *c.vf_shape), c.tau_vf)  # eq. 1
        v_f = act(vf_u)  # (B, T, 4, 11, 15), eq. 2
        # V_S's convolution as one (120, 660) matrix product over all frames: the same sums as
        # self.vs (step mode), with a third of conv2d's time forward and backward on the CPU
        kernel = torch.cat([self.vs.weight.flatten(), self.vs.weight.new_zeros(1)])[self.vs_index]
        n_pos = c.vs_shape[0] * c.vs_shape[1]
        vs_x = F.linear(v_f.reshape(B * T, -1), kernel, self.vs.bias.repeat_interleave(n_pos))  # (B*T, 120)
        v_s = act(leaky_scan(vs_x.reshape(B, T, c.vs_maps, *c.vs_shape), c.tau_vs))  # eq. 1-2
        # PFC's kernel covers the whole V_S map (ModelConfig checks it): a linear map of its 120 values
        pfc_x = F.linear(v_s.reshape(B, T, -1), self.pfc_from_vs.weight.flatten(1), self.pfc_from_vs.bias)
        return v_f, v_s, pfc_x  # ..., (B, T, 20)

    # ---- the recurrent part (eq. 3-4): one step as written, and the fused loop of `forward` -------

    def cell(self, pfc_x, pfc_u, ms_u, mf_u, pfc_y, ms_y, mf_y):
        """PFC, M_S, M_F at t from PFC's input at t (B, 20) and the states / activations at t - 1.

        Eq. 3 term by term; `step` uses it, and `recurrent` computes the same numbers for a sequence.
        """
        c = self.cfg
        m_prev = torch.cat([ms_y, mf_y], dim=-1)  # [M_S, M_F](t-1), (B, 80)
        pfc_u = leaky(pfc_u, pfc_x + self.pfc_rec(torch.cat([pfc_y, ms_y], dim=-1)), c.tau_pfc)
        pfc_y = act(pfc_u)  # PFC(t), (B, 20)
        ms_u = leaky(ms_u, self.ms_from_pfc(pfc_y) + self.ms_rec(m_prev), c.tau_ms)  # (B, 30)
        mf_u = leaky(mf_u, self.mf_rec(m_prev), c.tau_mf)  # (B, 50)
        return pfc_u, ms_u, mf_u, pfc_y, act(ms_u), act(mf_u)

    def scan_inputs(self, pfc_x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """`recurrent`'s loop operands from PFC's input (B, T, 20): x (T, B, 100), the block matrix
        w_rec (100, 100) and w_pfc_m (20, 80) (inputs and weights scaled for u' = 2u/3), and M_S's and
        M_F's per-unit 1/tau (80,)."""
        c = self.cfg
        B, T, P = pfc_x.shape
        S, M = c.ms_units, c.ms_units + c.mf_units
        k = 2.0 / 3.0 * 1.7159
        zero = pfc_x.new_zeros
        w_rec = torch.cat(
            [
                torch.cat([self.pfc_rec.weight, zero(P, c.mf_units)], dim=1),  # PFC <- [PFC, M_S]
                torch.cat([zero(S, P), self.ms_rec.weight], dim=1),  # M_S <- [M_S, M_F]
                torch.cat([zero(c.mf_units, P), self.mf_rec.weight], dim=1),  # M_F <- [M_S, M_F]
            ]
        )  # (out 100, in 100)
        w_rec = k * w_rec.t()  # (in, out) for z @ w
        w_pfc_m = k * torch.cat([self.ms_from_pfc.weight, zero(c.mf_units, P)]).t()  # PFC(t) -> M_S, (20, 80)
        b_m = torch.cat([self.ms_from_pfc.bias, self.mf_rec.bias])  # (80,)
        x = (2.0 / 3.0) * torch.cat([pfc_x, b_m.expand(B, T, M)], dim=-1).transpose(0, 1).contiguous()
        rate_m = torch.cat(
            [pfc_x.new_full((S,), 1.0 / c.tau_ms), pfc_x.new_full((c.mf_units,), 1.0 / c.tau_mf)]
        )
        return x, w_rec, w_pfc_m, rate_m

    def recurrent(
        self, pfc_x: torch.Tensor, pfc_noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """PFC, M_S, M_F for t = 1..T from PFC's input (B, T, 20) -> their activations over t.

        `pfc_noise` (B, T, 20), training only and not in the paper: added to PFC's internal state u
        after each step's update (TrainConfig.pfc_noise); None: the equations as written.

        The equations of `cell`, rearranged so that a step costs two matmuls and two tanh calls:
        - each state is kept as u' = 2u/3, so y = 1.7159 tanh(u'); eq. 3 is linear in u, so u' obeys
          it with inputs and biases scaled by 2/3 and the weights applied to tanh(u') by 2/3 * 1.7159;
        - the inputs from t - 1 into all three layers are one block matrix over [PFC, M_S, M_F](t-1),
          with PFC's input from V_S and the M_S / M_F biases as its additive term (addmm);
        - M_S and M_F share one leaky update with a per-unit 1/tau.
        """
        c = self.cfg
        P, S = c.pfc_units, c.ms_units
        x, w_rec, w_pfc_m, rate_m = self.scan_inputs(pfc_x)
        kicks = 2.0 / 3.0 * pfc_noise.transpose(0, 1) if pfc_noise is not None else None  # u' = 2u/3
        z = RecurrentScan.apply(x, w_rec, w_pfc_m, rate_m, 1.0 / c.tau_pfc, kicks)  # (T, B, 100)
        y = 1.7159 * z.transpose(0, 1)  # [PFC, M_S, M_F](t), (B, T, 100)
        return y[..., :P], y[..., P : P + S], y[..., P + S :]

    def output(self, mo_u: torch.Tensor) -> torch.Tensor:
        """M_O's internal state (..., 110) -> log-probabilities (..., 11, 10), softmax per group (eq. 4)."""
        c = self.cfg
        return F.log_softmax(mo_u.reshape(*mo_u.shape[:-1], c.n_channels, c.n_refs), dim=-1)

    # ---- sequence mode (training, open loop) ------------------------------------------------------

    def forward(
        self, images: torch.Tensor, return_activations: bool = False, pfc_noise: torch.Tensor | None = None
    ):
        """Images (B, T, 1, 48, 64) in [-1, 1] -> log-probs (B, T, 11, 10) [, activations dict].

        `pfc_noise` (B, T, 20): added to PFC's state each step (training only; see `recurrent`).

        Activations: v_f (B, T, 4, 11, 15), v_s (B, T, 8, 3, 5), pfc (B, T, 20), m_s (B, T, 30),
        m_f (B, T, 50), m_o (B, T, 11, 10) softmax probabilities.
        """
        c = self.cfg
        v_f, v_s, pfc_x = self.vision(images)
        pfc, m_s, m_f = self.recurrent(pfc_x, pfc_noise)  # (B, T, 20), (B, T, 30), (B, T, 50)
        log_probs = self.output(leaky_scan(self.mo(m_f), c.tau_mo))  # (B, T, 11, 10)
        if not return_activations:
            return log_probs
        acts = {
            "v_f": v_f,
            "v_s": v_s,
            "pfc": pfc,
            "m_s": m_s,
            "m_f": m_f,
            "m_o": log_probs.exp(),
        }
        return log_probs, acts

    # ---- step mode (closed-loop control) ----------------------------------------------------------

    def init_state(self, batch_size: int) -> State:
        """All internal states at zero (neutral), on the model's device and dtype (§III-E)."""
        c = self.cfg
        p = self.mo.weight

        def z(*shape):
            return torch.zeros(batch_size, *shape, device=p.device, dtype=p.dtype)

        return State(
            z(c.vf_maps, *c.vf_shape), z(c.vs_maps, *c.vs_shape), z(c.pfc_units),
            z(c.ms_units), z(c.mf_units), z(c.mo_units),
        )  # fmt: skip

    def step(self, image: torch.Tensor, state: State) -> tuple[torch.Tensor, State, dict]:
        """One step: image (B, 1, 48, 64) in [-1, 1] (zeros for occlusion), state at t - 1 ->
        (log-probs (B, 11, 10), state at t, activations {v_f, v_s, pfc, m_s, m_f, m_o})."""
        c = self.cfg
        if image.dim() != 4 or tuple(image.shape[1:]) != (1, c.image_height, c.image_width):
            raise ValueError(
                f"image must be (B, 1, {c.image_height}, {c.image_width}), got {tuple(image.shape)}"
            )
        vf_u = leaky(state.vf, self.vf(image), c.tau_vf)  # eq. 1, (B, 4, 11, 15)
        v_f = act(vf_u)
        vs_u = leaky(state.vs, self.vs(v_f), c.tau_vs)  # (B, 8, 3, 5)
        v_s = act(vs_u)
        pfc_x = self.pfc_from_vs(v_s).flatten(1)  # (B, 20)
        pfc_u, ms_u, mf_u, pfc_y, ms_y, mf_y = self.cell(
            pfc_x, state.pfc, state.ms, state.mf, act(state.pfc), act(state.ms), act(state.mf)
        )
        mo_u = leaky(state.mo, self.mo(mf_y), c.tau_mo)  # (B, 110)
        log_probs = self.output(mo_u)  # (B, 11, 10)
        acts = {"v_f": v_f, "v_s": v_s, "pfc": pfc_y, "m_s": ms_y, "m_f": mf_y, "m_o": log_probs.exp()}
        return log_probs, State(vf_u, vs_u, pfc_u, ms_u, mf_u, mo_u), acts


class GestureClassifier(nn.Module):
    """Pretraining network (a) of §III-F: V_I -> V_F -> V_S -> PFC -> softmax over the 4 gestures.

    PFC keeps its kernel over V_S and its time constant; its recurrence and the MTRNN links are
    removed. V_F / V_S / PFC kernels are the given model's own modules (shared, not copied); only
    the head (20 -> 4) is new, so `model.state_dict()` stays the end-to-end model's.
    """

    def __init__(self, model: VMDNN):
        super().__init__()
        self.model = model
        self.head = nn.Linear(model.cfg.pfc_units, model.cfg.n_gestures)

    def pfc(self, images: torch.Tensor) -> torch.Tensor:
        """Images (B, T, 1, 48, 64) in [-1, 1] -> PFC's activations (B, T, 20) without recurrence."""
        _, _, pfc_x = self.model.vision(images)
        return act(leaky_scan(pfc_x, self.model.cfg.tau_pfc))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Images (B, T, 1, 48, 64) in [-1, 1] -> gesture logits (B, T, 4) at every step."""
        return self.head(self.pfc(images))

    classify = forward

    def vision_parameters(self) -> list[nn.Parameter]:
        """The parameters pretraining trains: V_F, V_S, PFC kernel and bias, and the head."""
        m = self.model
        return [*m.vf.parameters(), *m.vs.parameters(), *m.pfc_from_vs.parameters(), *self.head.parameters()]


def load_vision(model: VMDNN, source: VMDNN | dict) -> list[str]:
    """Copy the visual pathway (V_F, V_S, PFC kernel and bias) from a model or state dict into `model`.

    Returns the names copied. A state dict of a GestureClassifier (keys 'model.vf.weight', ...) works too.
    """
    state = source.state_dict() if isinstance(source, nn.Module) else source
    own = model.state_dict()
    copied = {}
    for name, value in state.items():
        key = name.removeprefix("model.")
        if key.startswith(VISION_PREFIXES) and key in own:
            if own[key].shape != value.shape:
                raise ValueError(
                    f"vision parameter {key}: shape {tuple(value.shape)} != {tuple(own[key].shape)}"
                )
            copied[key] = value
    if not copied:
        raise ValueError("no vision parameters (vf.*, vs.*, pfc_from_vs.*) in the source")
    model.load_state_dict(copied, strict=False)
    return sorted(copied)
