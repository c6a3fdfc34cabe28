"""VMDNN model: parameter shapes, leaky integration, sequence vs step mode, pretraining classifier."""

import pytest
import torch

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.model import VMDNN, GestureClassifier, RecurrentScan, leaky, leaky_scan, load_vision
from vmdnn_cli.model_config import (
    CONDITIONS,
    DEFAULT_UNITS,
    ModelConfig,
    config_from_dict,
    get_condition,
    parse_units,
    units_of,
)


def images(B: int, T: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, T, 1, 48, 64, generator=g) * 2 - 1  # (B, T, 1, 48, 64) in [-1, 1]


def run_steps(model: VMDNN, x: torch.Tensor):
    state = model.init_state(x.shape[0])
    outs, acts = [], []
    for t in range(x.shape[1]):
        out, state, a = model.step(x[:, t], state)
        outs.append(out)
        acts.append(a)
    return torch.stack(outs, 1), {k: torch.stack([a[k] for a in acts], 1) for k in acts[0]}


def test_config_defaults_follow_the_paper():
    cfg = ModelConfig()
    assert cfg.vf_shape == (11, 15) and cfg.vs_shape == (3, 5) and cfg.mo_units == 110
    assert (cfg.tau_vf, cfg.tau_ms, cfg.tau_mf, cfg.tau_mo) == (1, 70, 2, 1)
    assert {n: (get_condition(n).tau_vs, get_condition(n).tau_pfc) for n in CONDITIONS} == {
        "cnn-fast": (1, 1),
        "cnn-slow": (1, 150),
        "mstnn-fast": (15, 1),
        "mstnn-slow": (15, 150),
    }
    assert config_from_dict(get_condition("cnn-slow").__dict__) == get_condition("cnn-slow")


def test_unknown_condition_names_the_choices():
    with pytest.raises(VMDNNError, match="unknown condition 'x'; choose one of cnn-fast"):
        get_condition("x")


def test_units_set_the_pfc_and_mtrnn_sizes():
    cfg = get_condition("mstnn-slow", **parse_units("40, 60,100"))
    assert (cfg.pfc_units, cfg.ms_units, cfg.mf_units, cfg.tau_pfc) == (40, 60, 100, 150.0)
    assert units_of(cfg) == "40,60,100" and units_of(ModelConfig()) == "20,30,50" and parse_units("paper") == {}
    assert parse_units(None) == parse_units("") == parse_units(DEFAULT_UNITS) == {"pfc_units": 80, "ms_units": 120, "mf_units": 200}
    assert units_of({"pfc_units": 40}) == "40,30,50"  # a stored config without a size: the paper's
    shapes = {n: tuple(p.shape) for n, p in VMDNN(cfg).named_parameters()}
    assert shapes["pfc_from_vs.weight"] == (40, 8, 3, 5) and shapes["mf_rec.weight"] == (100, 60 + 100)
    assert shapes["vs.weight"] == (8, 4, 7, 7) and shapes["mo.weight"] == (110, 100)  # vision, M_O unchanged
    for bad in ("20,30", "20,0,50", "a,b,c", "1,2,3,4"):
        with pytest.raises(VMDNNError, match="give three positive whole numbers"):
            parse_units(bad)
    with pytest.raises(VMDNNError, match="ms_units must be >= 1"):
        ModelConfig(ms_units=0)


def test_parameter_shapes():
    shapes = {n: tuple(p.shape) for n, p in VMDNN(ModelConfig()).named_parameters()}
    assert shapes["vf.weight"] == (4, 1, 8, 8)
    assert shapes["vs.weight"] == (8, 4, 7, 7)
    assert shapes["pfc_from_vs.weight"] == (20, 8, 3, 5)
    assert shapes["pfc_rec.weight"] == (20, 20 + 30)
    assert shapes["ms_from_pfc.weight"] == (30, 20) and shapes["ms_rec.weight"] == (30, 30 + 50)
    assert shapes["mf_rec.weight"] == (50, 30 + 50)
    assert shapes["mo.weight"] == (110, 50)
    assert [shapes[b] for b in ("pfc_from_vs.bias", "ms_from_pfc.bias", "mf_rec.bias", "mo.bias")] == [
        (20,),
        (30,),
        (50,),
        (110,),
    ]


def test_forward_gives_log_probs_per_group():
    model = VMDNN(ModelConfig())
    lp, acts = model(images(2, 6), return_activations=True)
    assert lp.shape == (2, 6, 11, 10)
    torch.testing.assert_close(lp.exp().sum(-1), torch.ones(2, 6, 11))
    assert {k: tuple(v.shape) for k, v in acts.items()} == {
        "v_f": (2, 6, 4, 11, 15),
        "v_s": (2, 6, 8, 3, 5),
        "pfc": (2, 6, 20),
        "m_s": (2, 6, 30),
        "m_f": (2, 6, 50),
        "m_o": (2, 6, 11, 10),
    }


def test_leaky_scan_matches_the_step_rule():
    x = torch.randn(3, 40, 5)
    u, us = torch.zeros(3, 5), []
    for t in range(40):
        u = leaky(u, x[:, t], 15.0)
        us.append(u)
    torch.testing.assert_close(leaky_scan(x, 15.0), torch.stack(us, 1), atol=1e-6, rtol=1e-5)


def test_time_constant_sets_how_long_a_step_input_is_held():
    """V_S gets one frame at t = 0 and blank frames after: tau 1 forgets it, tau 150 keeps most."""
    x = torch.zeros(1, 21, 1, 48, 64)
    x[:, 0] = images(1, 1)[:, 0]

    def vs_trace(tau_vs: float) -> torch.Tensor:  # V_S internal state with the frame minus without it
        model = VMDNN(get_condition("cnn-fast", tau_vs=tau_vs))
        with_frame, blank = model.init_state(1), model.init_state(1)
        trace = []
        for t in range(21):
            _, with_frame, _ = model.step(x[:, t], with_frame)
            _, blank, _ = model.step(torch.zeros(1, 1, 48, 64), blank)
            trace.append((with_frame.vs - blank.vs).abs().sum().item())
        return torch.tensor(trace)

    fast, slow = vs_trace(1.0), vs_trace(150.0)
    assert fast[0] > 0 and fast[1:].max() < 1e-6 * fast[0]
    assert slow[20] > 0.8 * slow[0]  # (149/150)^20 = 0.875


@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_sequence_and_step_mode_agree(condition):
    torch.manual_seed(0)
    model = VMDNN(get_condition(condition))
    x = images(2, 25)
    x[:, 18:] = 0  # occlusion from t = 18 on, as `occlude` feeds it
    with torch.no_grad():
        lp_seq, acts_seq = model(x, return_activations=True)
        lp_step, acts_step = run_steps(model, x)
    torch.testing.assert_close(lp_step, lp_seq, atol=1e-5, rtol=0)
    for k in acts_seq:
        torch.testing.assert_close(acts_step[k], acts_seq[k], atol=1e-5, rtol=0)


@pytest.mark.parametrize("condition", ["cnn-fast", "mstnn-slow"])
def test_sequence_mode_gradients_are_the_step_equations(condition):
    """`forward` writes V_S's convolution as a matrix and the recurrent loop's backward by hand
    (`RecurrentScan`); its gradients of every parameter are those autograd takes through `step`
    (conv2d and eq. 3 as written), in double precision."""
    torch.manual_seed(1)
    model = VMDNN(get_condition(condition)).double()
    x, target = images(3, 30).double(), torch.softmax(torch.randn(3, 30, 11, 10, dtype=torch.float64), -1)

    def grads(loss):
        model.zero_grad()
        loss.backward()
        return {n: p.grad.clone() for n, p in model.named_parameters()}

    seq = grads((model(x) * target).sum())
    state, total = model.init_state(3), 0.0
    for t in range(30):
        log_probs, state, _ = model.step(x[:, t], state)
        total = total + (log_probs * target[:, t]).sum()
    steps = grads(total)
    assert set(seq) == set(steps) and len(seq) == 14
    for name in seq:
        torch.testing.assert_close(seq[name], steps[name], atol=1e-9, rtol=1e-7, msg=name)


def test_recurrent_scan_backward_is_the_derivative():
    """The hand-written BPTT of `RecurrentScan` against finite differences, every input that has a
    gradient (the inputs, both weight matrices, the PFC noise), with uneven time constants."""
    g = torch.Generator().manual_seed(2)

    def rand(*shape):
        return (0.5 * torch.randn(*shape, generator=g, dtype=torch.float64)).requires_grad_()

    P, M = 3, 4
    x, w_rec, w_pfc_m, kicks = rand(6, 2, P + M), rand(P + M, P + M), rand(P, M), rand(6, 2, P)
    rate_m = torch.tensor([1 / 70, 1 / 70, 0.5, 0.5], dtype=torch.float64)
    assert torch.autograd.gradcheck(
        lambda x, w, v, k: RecurrentScan.apply(x, w, v, rate_m, 1 / 5, k), (x, w_rec, w_pfc_m, kicks)
    )
    assert torch.autograd.gradcheck(lambda x, w: RecurrentScan.apply(x, w, w_pfc_m, rate_m, 0.3, None), (x, w_rec))


def test_pfc_noise_kicks_the_pfc_state_after_each_update():
    """forward's pfc_noise is added to PFC's state u right after its update: zero noise is no noise,
    nothing moves before the first kick, at it PFC(t) = act(u(t) + n(t)), and the motor layers,
    reading PFC, move after it."""
    torch.manual_seed(0)
    model = VMDNN(get_condition("mstnn-slow"))
    x = images(2, 12)
    noise = torch.zeros(2, 12, 20)
    noise[:, 5] = 0.5 * torch.randn(2, 20, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        plain, plain_acts = model(x, return_activations=True)
        torch.testing.assert_close(model(x, pfc_noise=torch.zeros(2, 12, 20)), plain, atol=1e-6, rtol=0)
        kicked, acts = model(x, return_activations=True, pfc_noise=noise)
        state = model.init_state(2)
        for t in range(6):
            _, state, _ = model.step(x[:, t], state)  # state.pfc: u(5) after the sixth step
    torch.testing.assert_close(kicked[:, :5], plain[:, :5], atol=1e-6, rtol=0)
    torch.testing.assert_close(acts["pfc"][:, :5], plain_acts["pfc"][:, :5], atol=1e-6, rtol=0)
    torch.testing.assert_close(acts["pfc"][:, 5], 1.7159 * torch.tanh((state.pfc + noise[:, 5]) * 2 / 3),
                               atol=1e-5, rtol=0)  # fmt: skip
    assert (acts["pfc"][:, 11] - plain_acts["pfc"][:, 11]).abs().max() > 1e-2  # tau 150: the kick stays
    assert (acts["m_s"][:, 6:] - plain_acts["m_s"][:, 6:]).abs().max() > 1e-4  # M_S reads PFC


def test_gesture_classifier_shares_vision_and_keeps_its_head_apart():
    model = VMDNN(get_condition("mstnn-slow"))
    clf = GestureClassifier(model)
    assert clf.classify(images(2, 5)).shape == (2, 5, 4)
    assert clf.model.vf is model.vf
    assert not any(k.startswith("head") for k in model.state_dict())
    trained = {id(p) for p in clf.vision_parameters()}
    assert id(model.vf.weight) in trained and id(model.mo.weight) not in trained


def test_load_vision_copies_only_the_visual_pathway():
    src, dst = VMDNN(ModelConfig()), VMDNN(ModelConfig())
    before = {k: v.clone() for k, v in dst.state_dict().items()}
    copied = load_vision(dst, GestureClassifier(src).state_dict())
    assert copied == sorted(f"{m}.{p}" for m in ("pfc_from_vs", "vf", "vs") for p in ("bias", "weight"))
    for k, v in dst.state_dict().items():
        expected = src.state_dict()[k] if k in copied else before[k]
        torch.testing.assert_close(v, expected)


def test_model_module_imports_only_torch_and_its_config():
    import ast
    import inspect

    import vmdnn_cli.model as module

    tree = ast.parse(inspect.getsource(module))
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert {n.split(".")[0] for n in names} - {"__future__", "typing"} <= {"torch", "vmdnn_cli"}
    assert {n for n in names if n.startswith("vmdnn_cli")} == {"vmdnn_cli.model_config"}
