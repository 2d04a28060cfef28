"""The parameters of ``sampler: {type: kdpar}`` and its two presets.

The table with every parameter is in the package docstring (:mod:`kdpar.samplers.kdpar`).
``preset`` picks a set of defaults: ``default`` is the best measured one (docs/quality.md),
``paper`` the paper's algorithm as published. A parameter given explicitly overrides the
preset's value.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from kdpar.config import Config, PluginParams
from kdpar.samplers.kdpar.layout import KernelParams, bytes_per_node, bytes_per_sample

PRESETS: dict[str, dict[str, Any]] = {
    # the best measured: a stratified base layer, stratified darts in stages (every pixel's
    # count a power of two), budgets after the base pass, the balance-heuristic
    # reconstruction inside each pixel
    "default": {},
    # sections 4-6 as published: Poisson darts with rejection into the worst leaves, eq. 6
    # everywhere, eq. 9 from the prepare tree, extended borders, eq. 10 as written
    "paper": {
        "base_fraction": 0.0, "budgets": "prepare", "budget_volume_share": 0.0,
        "dart_mode": "poisson", "refine_capacity": 8, "split_rule": "longest",
        "reconstruction": "paper", "noise_removal": True, "counts": "any",
    },
}


class KdparParams(PluginParams):
    type: Literal["kdpar"] = "kdpar"
    preset: Literal["default", "paper"] = Field(
        default="default", description="default: the best measured; paper: as published")
    # prepare (section 4, eq. 1)
    omega: float = Field(default=1.0, ge=0.0, le=1.0,
                         description="eq. 1 omega: N_Delta = omega N_T D / M_c + 1")
    M_c: float = Field(default=float(1 << 20), gt=0,
                       description="eq. 1: sample coordinates one subspace may hold")
    initial_fraction_min: float = Field(default=0.01, ge=0.0, le=1.0,
                                        description="N_I at least this x N_T")
    initial_fraction_max: float = Field(default=0.05, gt=0.0, le=1.0,
                                        description="N_I at most this x N_T")
    prepare_capacity: int = Field(default=512, ge=2, description="U_Omega of prepare")
    budgets: Literal["base_pass", "prepare"] = Field(
        default="base_pass", description="eq. 9's errors: from every pixel's base layer "
        "(a parallel prelude) or from the prepare tree (eq. 5)")
    budget_power: float = Field(default=0.5, gt=0.0, le=2.0,
                                description="eq. 9 eps_i = sum over pixels of funding^power")
    budget_volume_share: float = Field(default=0.3, ge=0.0, le=1.0,
                                       description="beta: budgets by volume mixed into eq. 9")
    alpha_blend_prepare: bool = Field(default=True,
                                      description="eq. 6 blend in the prepare tree too")
    # the stratified base layer
    base_fraction: float = Field(default=0.25, ge=0.0, le=1.0,
                                 description="share of spp every pixel gets up front "
                                 "(0: none, the paper)")
    base_min: int = Field(default=2, ge=1, description="base points per pixel at least")
    # refine (section 5)
    dart_mode: Literal["sobol", "poisson", "best_candidate"] = Field(
        default="sobol", description="sobol: stratified darts, warped per-pixel Sobol "
        "points in stages; poisson: the paper's darts with rejection; best_candidate: "
        "the paper's loop with the farthest of dart_tries candidates, no rejection")
    stages: int = Field(default=8, ge=1, le=64, description="rounds of sobol darts")
    refine_capacity: int = Field(default=32, ge=2, le=64, description="U_Omega of refine")
    split_rule: Literal["variation", "longest"] = Field(
        default="variation", description="sub-tree splits across the largest variation, or "
        "along the longest dimension of the metric")
    warp: float = Field(default=0.25, ge=0.0, le=1.0,
                        description="share of a pixel's darts warped to its high-variance "
                        "leaves at 4 spp (x 4 / spp above)")
    variance_prior: float = Field(default=4.0, ge=0.0,
                                  description="shrinkage of a leaf's variance to its parent's")
    max_factor: float = Field(default=16.0, ge=1.0,
                              description="a pixel gets at most this x spp samples")
    counts: Literal["any", "power_of_two"] = Field(
        default="power_of_two", description="power_of_two: a pixel's count stays a power "
        "of two of its sequence (stages of doublings, net-half errors); any: counts in "
        "proportion to the half-buffer error")
    funding_power: float = Field(default=1.0, gt=0.0, le=1.0,
                                 description="power_of_two: a pixel's doublings are ranked "
                                 "by error^power per sample (1: relMSE's order; 0.5: mean "
                                 "|error|'s, flatter)")
    rho: float = Field(default=0.5, gt=0.0, le=1.0, description="eq. 4 rho")
    nonimage_extent: float = Field(default=4.0, gt=0.0,
                                   description="pixel units a non-image dimension spans")
    dart_tries: int = Field(default=8, ge=1, le=1000,
                            description="Poisson candidates per dart, then the best (the "
                            "candidates of a best_candidate dart)")
    batch_size: int = Field(default=64, ge=1, description="B: Poisson darts per oracle call")
    # error (eq. 5-8)
    eps0: float = Field(default=0.02, gt=0.0, description="eq. 5: |f - f~| / (f~ + eps0)")
    alpha_blend: bool = Field(default=True, description="eq. 6 blend with the parent")
    alpha_mode: Literal["linear", "log"] = Field(
        default="linear", description="eq. 6: Gaussian of the volume or of its logarithm")
    feature_size: float = Field(default=1.0, gt=0.0,
                                description="eq. 6, in mean refine-leaf volumes")
    delta: float = Field(default=1.0, gt=0.0, description="eq. 6 width")
    f_dep: bool = Field(default=True, description="eq. 7 when the oracle gives depth")
    f_mot: bool = Field(default=True, description="eq. 8 when the oracle gives velocity")
    f_strength: float = Field(default=1.0, ge=0.0,
                              description="lambda of F_x = (1 + l F_dep)(1 + l F_mot)")
    coc_min: float = Field(default=0.25, gt=0.0, description="eq. 7: CoC clamp, pixels")
    # anisotropy (section 5.3)
    anisotropic: bool = Field(default=True, description="§5.3 anisotropic Poisson darts")
    anisotropy: float = Field(default=0.5, ge=0.0, description="stretch per unit |a|")
    max_stretch: float = Field(default=4.0, ge=1.0, description="the stretch at most")
    # borders (section 5.4)
    border_extension: bool = Field(default=True, description="§5.4 bands of fake samples")
    # reconstruction (section 6)
    reconstruction: Literal["balance", "paper"] = Field(
        default="balance", description="balance: each pixel from its own samples, balance-"
        "heuristic weights; paper: eq. 10 over the leaves")
    noise_removal: bool = Field(default=False, description="§6.1 kNN outlier removal")
    outlier_k: int = Field(default=8, ge=2, le=64, description="§6.1 group size")
    outlier_tau: float = Field(default=3.0, gt=0.0, description="§6.1 ratio to the variance")
    outlier_floor: float = Field(default=20.0, ge=0.0, description="§6.1 relative floor")
    final_split_extent: float = Field(default=1.0, gt=0.0,
                                      description="nonimage_extent of the final split")
    sheared: bool = Field(default=False, description="§6.2 sheared eq. 10 (paper path)")
    shear_steps: int = Field(default=16, ge=1, le=256, description="time slices at most")
    shear_lens: bool = Field(default=True, description="§6.2: the lens part too")
    lens_shear_steps: int = Field(default=4, ge=1, le=32, description="lens cells at most")

    @model_validator(mode="before")
    @classmethod
    def _preset(cls, data: Any) -> Any:
        """Fill the preset's values for the keys not given explicitly."""
        if isinstance(data, dict):
            preset = data.get("preset", "default")
            if preset in PRESETS:
                return {**PRESETS[preset], **data}
        return data

    @model_validator(mode="after")
    def _check(self) -> KdparParams:
        if self.initial_fraction_min > self.initial_fraction_max:
            raise ValueError("initial_fraction_min exceeds initial_fraction_max")
        if self.budgets == "base_pass" and self.base_fraction <= 0.0:
            raise ValueError("budgets: base_pass needs a base layer (base_fraction > 0)")
        if self.dart_mode == "sobol" and self.base_fraction <= 0.0:
            raise ValueError("dart_mode: sobol needs a base layer (base_fraction > 0)")
        return self

    @property
    def staged(self) -> bool:
        """The stratified path (base layer, sobol darts in stages, balance heuristic)."""
        return self.dart_mode == "sobol"

    @property
    def wants_aux(self) -> bool:
        return self.f_dep or self.f_mot or self.sheared

    @staticmethod
    def memory_estimate(config: Config, d: int) -> int:
        """Bytes of the data the render holds at once, roughly: the largest subspace's tree
        and samples (a worker holds one; budgets are uneven: allow 2x the mean) plus, in the
        main process, the prepare samples and (with ``budgets: base_pass``) the base layer
        between the prelude and the tasks."""
        from kdpar.samplers.kdpar.base_layer import base_spp
        from kdpar.samplers.kdpar.budgets import subspace_count

        p = config.sampler
        n_t = config.total_samples
        per_sample = bytes_per_sample(d) + 8    # + the round's point copy
        per_node = bytes_per_node(d, p.refine_capacity)
        per_sub = n_t / subspace_count(n_t, d, p.omega, p.M_c) * 2.0
        main = n_t * p.initial_fraction_max * per_sample
        if p.budgets == "base_pass":
            b = base_spp(config.samples.spp, p.base_fraction, p.base_min,
                         p.counts == "power_of_two")
            main += b * config.image.width * config.image.height * per_sample
        return int(min(per_sub, n_t) * (per_sample + 2.0 * per_node) + main)


def kernel_params(p: KdparParams, capacity: int, width: int, height: int,
                  camera: dict | None, tdim: int, have_aux: bool, spp: float = 1.0
                  ) -> KernelParams:
    """The :class:`~.layout.KernelParams` of a tree with leaf capacity ``capacity``.

    ``feature_size`` (and ``delta`` in linear mode) are given in units of the mean volume of
    a refine leaf, ``refine_capacity / spp`` pixel columns, so that alpha_f (eq. 6) means
    the same at every spp; the kernels get them in pixel columns.
    """
    leaf = p.refine_capacity / max(float(spp), 1e-9)
    lens = float(camera.get("lens_radius", 0.0)) if camera else 0.0
    return KernelParams(
        rho=float(p.rho),
        capacity=int(capacity),
        eps0=float(p.eps0),
        feature_size=float(p.feature_size * leaf),
        delta=float(p.delta if p.alpha_mode == "log" else p.delta * leaf),
        log_mode=p.alpha_mode == "log",
        blend=bool(p.alpha_blend),
        anisotropy=float(p.anisotropy if p.anisotropic else 0.0),
        max_stretch=float(p.max_stretch),
        tries=int(p.dart_tries),
        best_candidate=p.dart_mode == "best_candidate",
        f_strength=float(p.f_strength),
        c1=float(camera.get("focal_length_px", 1.0)) if camera else 1.0,
        focus=float(camera.get("focus_distance", 1.0)) if camera else 1.0,
        lens_radius=lens,
        coc_min=float(p.coc_min),
        use_f_dep=bool(p.f_dep and have_aux and lens > 0.0),
        use_f_mot=bool(p.f_mot and have_aux and tdim >= 0),
        tdim=int(tdim),
        log_pixels=float(np.log(float(width) * float(height))),
    )
