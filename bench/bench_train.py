"""Benchmark one training epoch: the optimized VMDNN against a straightforward per-step version.

    python bench/bench_train.py [--trials 200] [--steps 120] [--batch-size 10] [--threads 0]

Both compute forward + backward of eq. 1-5 over the same mini-batches (the default training config's
batch size) with the same parameters. The optimized model (`vmdnn_cli.model.VMDNN.forward`) runs
the convolutions over all B*T frames at once and only the recurrent PFC / M_S / M_F part per step;
the reference below calls every convolution and matmul once per time step in a Python loop. A third,
"autograd loop", is the optimized model as it was before V_S's convolution became one matrix product
and the recurrent loop got its hand-written backward (`model.RecurrentScan`): conv2d for V_S and
PFC's kernel, and autograd through the same rearranged loop. The benchmark prints trial-steps per
second for each, the optimized model's speed-up over the other two, and checks that the losses and
the gradients agree. Data are random (images, teaching softmax): speed does not depend on content.
"""

from __future__ import annotations

import argparse
import time

import torch
import torch.nn.functional as F

from vmdnn_cli.encoding import encode
from vmdnn_cli.model import VMDNN, act, leaky_scan
from vmdnn_cli.model_config import get_condition
from vmdnn_cli.train_config import TrainConfig
from vmdnn_cli.training import kl_loss, set_threads, to_float_images


def reference_forward(m: VMDNN, images: torch.Tensor) -> torch.Tensor:
    """Eq. 1-4 one step at a time, as written: images (B, T, 1, 48, 64) -> log-probs (B, T, 11, 10)."""
    c = m.cfg
    B, T = images.shape[:2]

    def act(u):
        return 1.7159 * torch.tanh(2.0 / 3.0 * u)

    def leak(u, x, tau):
        return (1 - 1 / tau) * u + (1 / tau) * x

    vf = images.new_zeros(B, c.vf_maps, *c.vf_shape)
    vs = images.new_zeros(B, c.vs_maps, *c.vs_shape)
    pfc, ms, mf = (
        images.new_zeros(B, c.pfc_units),
        images.new_zeros(B, c.ms_units),
        images.new_zeros(B, c.mf_units),
    )
    mo = images.new_zeros(B, c.mo_units)
    out = []
    for t in range(T):
        pfc_prev, ms_prev, mf_prev = act(pfc), act(ms), act(mf)  # y at t - 1
        vf = leak(vf, F.conv2d(images[:, t], m.vf.weight, m.vf.bias, stride=c.vf_stride), c.tau_vf)
        vs = leak(vs, F.conv2d(act(vf), m.vs.weight, m.vs.bias, stride=c.vs_stride), c.tau_vs)
        pfc_in = F.conv2d(act(vs), m.pfc_from_vs.weight, m.pfc_from_vs.bias).flatten(1)
        pfc_in = pfc_in + F.linear(torch.cat([pfc_prev, ms_prev], 1), m.pfc_rec.weight)
        pfc = leak(pfc, pfc_in, c.tau_pfc)
        ms_in = F.linear(act(pfc), m.ms_from_pfc.weight, m.ms_from_pfc.bias)
        ms_in = ms_in + F.linear(torch.cat([ms_prev, mf_prev], 1), m.ms_rec.weight)
        mf_in = F.linear(torch.cat([ms_prev, mf_prev], 1), m.mf_rec.weight, m.mf_rec.bias)
        ms, mf = leak(ms, ms_in, c.tau_ms), leak(mf, mf_in, c.tau_mf)
        mo = leak(mo, F.linear(act(mf), m.mo.weight, m.mo.bias), c.tau_mo)
        out.append(F.log_softmax(mo.view(B, c.n_channels, c.n_refs), dim=-1))
    return torch.stack(out, dim=1)


def autograd_forward(m: VMDNN, images: torch.Tensor) -> torch.Tensor:
    """The optimized forward before `RecurrentScan`: conv2d over all frames, autograd through the loop."""
    c = m.cfg
    B, T = images.shape[:2]
    x = images.reshape(B * T, 1, c.image_height, c.image_width)
    v_f = act(leaky_scan(m.vf(x).reshape(B, T, c.vf_maps, *c.vf_shape), c.tau_vf))
    v_s = act(leaky_scan(m.vs(v_f.reshape(B * T, c.vf_maps, *c.vf_shape)).reshape(B, T, -1), c.tau_vs))
    pfc_x = m.pfc_from_vs(v_s.reshape(B * T, c.vs_maps, *c.vs_shape)).reshape(B, T, c.pfc_units)
    P, S, M = c.pfc_units, c.ms_units, c.ms_units + c.mf_units
    xs, w_rec, w_pfc_m, rate_m = m.scan_inputs(pfc_x)  # the same operands as RecurrentScan's
    zero = pfc_x.new_zeros
    z, pfc_u, m_u, zs = zero(B, P + M), zero(B, P), zero(B, M), []
    for x_t in xs.unbind(0):
        r = torch.addmm(x_t, z, w_rec)
        pfc_u = torch.lerp(pfc_u, r[:, :P], 1.0 / c.tau_pfc)
        z_pfc = torch.tanh(pfc_u)
        m_u = torch.lerp(m_u, torch.addmm(r[:, P:], z_pfc, w_pfc_m), rate_m)
        z = torch.cat([z_pfc, torch.tanh(m_u)], dim=1)
        zs.append(z)
    m_f = 1.7159 * torch.stack(zs, dim=1)[..., P + S :]
    return m.output(leaky_scan(m.mo(m_f), c.tau_mo))


def epoch(model, forward, images, targets, batch_size) -> tuple[float, float]:
    """Forward + backward over all trials in mini-batches -> (seconds, summed loss)."""
    total, t0 = 0.0, time.perf_counter()
    for i in range(0, images.shape[0], batch_size):
        model.zero_grad(set_to_none=True)
        loss = kl_loss(
            forward(to_float_images(images[i : i + batch_size], "cpu")), targets[i : i + batch_size]
        )
        loss.backward()
        total += loss.item() * len(images[i : i + batch_size])
    return time.perf_counter() - t0, total


def main() -> None:
    default = TrainConfig()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--batch-size", type=int, default=default.batch_size)
    ap.add_argument("--threads", type=int, default=default.num_threads, help="0: all cores (as training)")
    ap.add_argument("--condition", default="mstnn-slow")
    ap.add_argument("--repeats", type=int, default=1, help="epochs timed per implementation (best kept)")
    args = ap.parse_args()
    set_threads(TrainConfig(num_threads=args.threads))
    torch.manual_seed(0)
    model = VMDNN(get_condition(args.condition))
    g = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (args.trials, args.steps, 48, 64), dtype=torch.uint8, generator=g)
    targets = encode(torch.rand(args.trials, args.steps, 11, generator=g) * 100 - 40).float()
    print(
        f"{args.trials} trials x {args.steps} steps, batch {args.batch_size}, condition {args.condition}, "
        f"{torch.get_num_threads()} threads, torch {torch.__version__}"
    )

    # same numbers: loss and gradients of one batch
    x, y = to_float_images(images[: args.batch_size], "cpu"), targets[: args.batch_size]
    grads = []
    for fwd in (model, lambda im: reference_forward(model, im), lambda im: autograd_forward(model, im)):
        model.zero_grad(set_to_none=True)
        loss = kl_loss(fwd(x), y)
        loss.backward()
        grads.append((loss.item(), torch.cat([p.grad.flatten() for p in model.parameters()])))
    (l_opt, g_opt), (l_ref, g_ref), (l_old, g_old) = grads
    grad_err = max(((g_opt - g).abs().max() / g.abs().max()).item() for g in (g_ref, g_old))
    print(
        f"check: loss optimized {l_opt:.6f} reference {l_ref:.6f} autograd loop {l_old:.6f}; "
        f"max gradient difference {grad_err:.1e} (relative)"
    )

    runs = {
        "optimized": model,
        "per-step reference": lambda im: reference_forward(model, im),
        "autograd loop": lambda im: autograd_forward(model, im),
    }
    results = {}
    for name, fwd in runs.items():
        best = min(epoch(model, fwd, images, targets, args.batch_size) for _ in range(args.repeats))
        results[name] = best
        rate = args.trials * args.steps / best[0]
        print(
            f"{name:>20}: {best[0]:7.2f} s/epoch  {rate:9.0f} trial-steps/s  loss {best[1] / args.trials:.4f}"
        )
    (t_opt, loss_opt), (t_ref, loss_ref), (t_old, _) = results.values()
    print(f"{'speed-up':>20}: {t_ref / t_opt:.2f}x over the per-step reference, {t_old / t_opt:.2f}x over the autograd loop")
    if abs(loss_opt - loss_ref) > 1e-4 * abs(loss_ref) or grad_err > 1e-3:
        raise SystemExit("the optimized and reference implementations disagree")


if __name__ == "__main__":
    main()
