"""VMDNN architecture and time constants (paper §IV-B), and the four conditions as named configs.

    >>> from vmdnn_cli.model_config import ModelConfig, get_condition
    >>> cfg = get_condition("mstnn-slow")        # tau_vs=15, tau_pfc=150
    >>> cfg.vf_shape, cfg.vs_shape               # ((11, 15), (3, 5))
    >>> wide = get_condition("mstnn-slow", **parse_units("40,60,100"))  # PFC, M_S, M_F twice the paper's
    >>> ours = get_condition("mstnn-slow", **parse_units(None))  # the default recipe's: 80, 120, 200

ModelConfig's defaults are the paper's sizes; `vmdnn pretrain` and `vmdnn train` build four times
them (DEFAULT_UNITS) unless given `--units` (`--units paper` or `20,30,50`: the paper's; why, and
what it was measured to do: docs/departures.md, docs/training.md).

Sizes are written (height, width); the paper writes them width x height ("15 x 11", "5 x 3").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from vmdnn_cli.errors import VMDNNError

UNITS = ("pfc_units", "ms_units", "mf_units")  # the sizes `--units` sets
DEFAULT_UNITS = "80,120,200"  # PFC, M_S, M_F of the default recipe: four times the paper's (not §IV-B's)


@dataclass(frozen=True)
class ModelConfig:
    condition: str = "mstnn-slow"  # name of the condition these taus belong to (§IV-B)
    # V_I: the camera image, grayscale in [-1, 1] (§IV-A, §IV-B)
    image_height: int = 48
    image_width: int = 64
    # V_F: 4 feature maps, 8 x 8 kernel, sampling factor 4 -> 11 x 15 (§IV-B)
    vf_maps: int = 4
    vf_kernel: int = 8
    vf_stride: int = 4
    # V_S: 8 feature maps, 7 x 7 kernel, sampling factor 2 -> 3 x 5 (§IV-B)
    vs_maps: int = 8
    vs_kernel: int = 7
    vs_stride: int = 2
    # PFC: 20 neurons, a 5 (w) x 3 (h) kernel over V_S with sampling factor 1 (§IV-B);
    # it covers the whole 3 x 5 map, so each PFC unit sees all of V_S
    pfc_units: int = 20
    pfc_kernel: tuple[int, int] = (3, 5)  # (h, w)
    # MTRNN: M_S 30, M_F 50, M_O 110 = 11 groups of 10 softmax units (§IV-B)
    ms_units: int = 30
    mf_units: int = 50
    n_channels: int = 11  # 7 arm joints, 2 neck joints, grasp, foveation (§IV-A)
    n_refs: int = 10  # softmax units per channel (§IV-B)
    # time constants (§IV-B): V_F 1; V_S 1 (CNN) or 15 (MSTNN); PFC 1 (fast) or 150 (slow);
    # M_S, M_F, M_O fixed at 70, 2, 1 throughout the experiments
    tau_vf: float = 1.0
    tau_vs: float = 15.0
    tau_pfc: float = 150.0
    tau_ms: float = 70.0
    tau_mf: float = 2.0
    tau_mo: float = 1.0
    # pretraining (§III-F): softmax classifier on PFC over the four gestures
    n_gestures: int = 4  # left, right, tall, long (§IV-C)

    def __post_init__(self) -> None:
        for name in (*UNITS, "tau_vf", "tau_vs", "tau_pfc", "tau_ms", "tau_mf", "tau_mo"):
            if getattr(self, name) < 1:
                raise VMDNNError(f"model config: {name} must be >= 1, got {getattr(self, name)}")
        vf_h, vf_w = self.vf_shape
        vs_h, vs_w = self.vs_shape
        if min(vf_h, vf_w, vs_h, vs_w) < 1:
            raise VMDNNError(f"model config: image {self.image_height}x{self.image_width} is too small")
        if tuple(self.pfc_kernel) != (vs_h, vs_w):
            raise VMDNNError(
                f"model config: pfc_kernel {tuple(self.pfc_kernel)} must cover the V_S map {(vs_h, vs_w)}"
            )

    @property
    def vf_shape(self) -> tuple[int, int]:
        """(h, w) of a V_F feature map: (48 - 8) // 4 + 1 = 11, (64 - 8) // 4 + 1 = 15."""
        return (
            (self.image_height - self.vf_kernel) // self.vf_stride + 1,
            (self.image_width - self.vf_kernel) // self.vf_stride + 1,
        )

    @property
    def vs_shape(self) -> tuple[int, int]:
        """(h, w) of a V_S feature map: (11 - 7) // 2 + 1 = 3, (15 - 7) // 2 + 1 = 5."""
        vf_h, vf_w = self.vf_shape
        return (
            (vf_h - self.vs_kernel) // self.vs_stride + 1,
            (vf_w - self.vs_kernel) // self.vs_stride + 1,
        )

    @property
    def mo_units(self) -> int:
        """M_O size: 11 x 10 = 110."""
        return self.n_channels * self.n_refs


# the four conditions of §IV-B: (tau_vs, tau_pfc)
CONDITIONS: dict[str, tuple[float, float]] = {
    "cnn-fast": (1.0, 1.0),
    "cnn-slow": (1.0, 150.0),
    "mstnn-fast": (15.0, 1.0),
    "mstnn-slow": (15.0, 150.0),
}


def get_condition(name: str, **overrides) -> ModelConfig:
    """The ModelConfig of a named condition; `overrides` replace other fields (e.g. tau_ms=50)."""
    if name not in CONDITIONS:
        raise VMDNNError(f"unknown condition '{name}'; choose one of {', '.join(CONDITIONS)}")
    tau_vs, tau_pfc = CONDITIONS[name]
    return replace(ModelConfig(), **{"condition": name, "tau_vs": tau_vs, "tau_pfc": tau_pfc, **overrides})


def parse_units(text: str | None) -> dict[str, int]:
    """'40,60,100' -> {'pfc_units': 40, 'ms_units': 60, 'mf_units': 100}: the PFC, M_S and M_F sizes.

    The paper's are 20, 30, 50 (§IV-B, "found empirically"; it notes the structure "can be extended
    depending on the complexity of the task"). None or "" gives DEFAULT_UNITS' sizes, "paper" {} (the
    paper's); VMDNNError on bad text.
    """
    if text is None or not str(text).strip():
        text = DEFAULT_UNITS
    if str(text).strip().lower() == "paper":
        return {}
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != len(UNITS) or not all(p.isascii() and p.isdigit() and int(p) >= 1 for p in parts):
        raise VMDNNError(f"--units '{text}': give three positive whole numbers PFC,M_S,M_F (the paper's: 20,30,50)")
    return dict(zip(UNITS, map(int, parts), strict=True))


def units_of(cfg: ModelConfig | dict) -> str:
    """'20,30,50': the PFC, M_S and M_F sizes of `cfg` (a ModelConfig, or its dict as a checkpoint or
    config.json stores it; a size it lacks, or anything else, gives the paper's), as parse_units reads them."""
    values = vars(cfg) if isinstance(cfg, ModelConfig) else cfg if isinstance(cfg, dict) else {}
    return ",".join(str(values.get(name, getattr(ModelConfig, name))) for name in UNITS)


def config_from_dict(d: dict) -> ModelConfig:
    """Rebuild a ModelConfig from `dataclasses.asdict(cfg)` (as stored in a checkpoint)."""
    known = ModelConfig.__dataclass_fields__
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise VMDNNError(f"model config: unknown fields {', '.join(unknown)}")
    d = dict(d)
    if "pfc_kernel" in d:
        d["pfc_kernel"] = tuple(d["pfc_kernel"])
    return ModelConfig(**d)
