"""docs/scenarios.md is generated from the scenario models and covers every field."""

from pathlib import Path

from aerowrench.experiments import docs

DOC = Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"


def test_scenario_doc_is_generated_from_the_models():
    assert DOC.read_text(encoding="utf-8") == docs.scenario_reference(), (
        "docs/scenarios.md is stale: python -m aerowrench.experiments.docs docs/scenarios.md")


def test_every_model_and_field_is_documented():
    listed = {m for _, m, _ in docs.SECTIONS}
    assert docs.reachable_models() <= listed, "a scenario table without a section in docs.SECTIONS"
    missing = [f"{m.__name__}.{n}" for m in docs.reachable_models() for n, f in m.model_fields.items()
               if not (f.description or (m.__name__, n) in docs.NOTES)]
    assert not missing, f"fields without a description or a docs.NOTES entry: {missing}"
    stale = [k for k in docs.NOTES if k[1] not in getattr(
        next((m for m in listed if m.__name__ == k[0]), None), "model_fields", {})]
    assert not stale, f"docs.NOTES entries for fields that no longer exist: {stale}"


def test_reference_rows_state_type_default_and_limits():
    text = docs.scenario_reference()
    assert "| `duration` | number | `20` | > 0, ≤ 3600 | s: simulated time |" in text
    assert "| `estimator` | string | `\"hybrid\"` | `momentum`, `acceleration`, `hybrid` |" in text
    assert "| `type` | string | `\"constant\"` | `constant`, `dryden`, `gust`, `sinusoid` |" in text
    assert "| `end` | number | `inf` | — |" in text
