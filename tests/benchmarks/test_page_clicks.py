from __future__ import annotations

from benchmarks.page_clicks import ON_RETINA_MM, landed, summary


def _click(status: str, clear: float, reason: str | None = None) -> dict[str, object]:
    task = {"status": status, "reason": reason}
    return {"status": status, "reason": reason, "tip_to_retina_mm": clear, "landed": landed(task, clear)}


def test_a_click_lands_only_done_with_the_tip_on_the_retina_either_side() -> None:
    assert landed({"status": "done"}, 0.0) and landed({"status": "done"}, -ON_RETINA_MM)
    assert not landed({"status": "done"}, 0.1)  # at rest above the retina on an estimate too shallow
    assert not landed({"status": "done"}, -0.08)  # into it
    assert not landed({"status": "refused"}, 0.0)


def test_the_summary_counts_the_landings_the_deepest_and_why_the_others_did_not_land() -> None:
    clicks = [
        _click("done", 0.01),
        _click("done", -0.03),
        _click("refused", 1.2, "guarded transit stopped"),
        _click("refused", 0.9, "guarded transit stopped"),
        _click("done", 0.12),
    ]
    s = summary(clicks)
    assert s["clicks"] == 5 and s["landed"] == 2 and s["deepest_mm"] == 0.03
    assert s["not_landed"] == {"guarded transit stopped": 2, "done 0.120 mm from the retina": 1}
    assert summary([_click("done", 0.02)])["deepest_mm"] == 0.0  # none went in
