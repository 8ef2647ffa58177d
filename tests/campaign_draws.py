"""Draws of the shipped robustness campaign, for tests that run one of them."""

from __future__ import annotations

from pathlib import Path

from ftc_core.campaign.spec import draw_overrides, load_spec
from ftc_core.params import load

SPEC = Path(__file__).resolve().parents[1] / "config" / "campaigns" / "robustness.yaml"


def campaign_draw(variation: str, index: int, seed: int = 11, spec_path: Path = SPEC) -> dict:
    """The overrides of one scenario of a shipped campaign (robustness.yaml unless named),
    as ftc_campaign draws it."""
    spec = load_spec(str(spec_path))
    v = next(v for v in spec.variations if v.name == variation)
    return draw_overrides(load(spec.base), {**spec.common, **v.params}, seed, variation, index)


def campaign_result(campaign: str, variation: str, index: int, seed: int = 11) -> dict:
    """result.json of one draw of config/campaigns/<campaign>.yaml, run offline on its base."""
    from ftc_core.scenario import run_offline
    path = SPEC.parent / f"{campaign}.yaml"
    draw = campaign_draw(variation, index, seed=seed, spec_path=path)
    return run_offline(load(load_spec(str(path)).base).updated(draw)).result
