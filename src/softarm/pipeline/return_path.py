r"""Stage ``return_path``: the return's stiffness coefficient chosen on the arm, by measurement.

How far p̄ may rise through the 60° return (``pick_and_place.stiffness_path_bar[2]``,
:mod:`softarm.control.stiffness_path`) depends on the arm: the Δp it needs to hold and swing,
its valves and ``safety.max_pressure_bar``. On the twin, 0.5 bar suits the nominal arm, while an
arm with 30 % less actuation gain does best at 0.3 bar (docs/constrained_ilc.md). With
``pick_and_place.return_bar_candidates`` set, this stage learns the return alone
(:func:`softarm.pipeline.learn.learn_phase`, the same step as ``softarm learn --task return``)
once per candidate c, into ``RUN/return_path/c_<c>``. It keeps the candidate with the lowest
score

.. math::

    s(c) = \operatorname{median}_r \max\left(\frac{e_{\alpha,r}(c)}{w_\alpha},
    \frac{e_{\beta,r}(c)}{w_\beta}\right),

where :math:`e_{a,r}` is the max error of axis a [deg] in repeat r of the learnt correction
(``floor_repeats``), and ``w`` are ``pick_and_place.return_score_weights_deg``: the return line
of issue 16, 1.5° and 1.0°. The median, not the mean: one repeat that draws a high actuation
gain moved the mean enough to choose the smaller coefficient on the nominal twin at seed 2
(scores 0.58 against 0.75), whose cycle was then worse.

**Ties go to the stiffer return.** Let :math:`c^*` have the lowest score. The stage keeps the
largest :math:`c \ge c^*` whose repeat scores are not significantly worse than those of
:math:`c^*`: a one-sided Mann–Whitney U test (:func:`scipy.stats.mannwhitneyu`, H₁: the scores
of :math:`c^*` are lower) with p ≥ ``pick_and_place.return_choice_significance`` (0.05). The
return learnt alone under-rates the higher raise as the cycle uses it: on the nominal twin
with the fill ceiling the two medians were 0.49 (0.3 bar) and 0.51 (0.5 bar), p = 0.5, while
the cycle held the return line in 33 of 50 trials with 0.3 bar and 50 of 50 with 0.5 bar
(docs/constrained_ilc.md). A clearly worse higher raise is still refused: on the arm with 30 %
less actuation gain, 0.5 bar's five repeats were all worse than 0.3 bar's (p = 0.004). With
too few repeats for the test to reach the level (fewer than 4 each at 0.05), or a level of 0,
the lowest score decides alone.
Everything is measured; nothing of the twin is read. A candidate whose path leaves the model's
p̄ range, or which the actuation limits refuse, is skipped with its reason. The choice is
written to ``RUN/return_path/choice.json`` and read back on resume. Cost: ``learning.iterations``
+ 1 + ``learning.repeats`` trials per candidate.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from softarm.pipeline.errors import UserError


def choose(
    cfg: Any, cell: Any, model: Any, run_dir: Path, override: bool, valves: Any = None
) -> dict[str, Any]:
    """Learn the return per candidate and return the choice record (module doc)."""
    from softarm.pipeline.cell import save_result
    from softarm.pipeline.learn import learn_phase
    from softarm.results import write_json

    pp = cfg.pick_and_place
    wa, wb = pp.return_score_weights_deg
    out = run_dir / "return_path"
    tried: list[dict[str, Any]] = []
    for c in pp.return_bar_candidates:
        sub = with_return_bar(cfg, c)
        work = out / f"c_{c:g}"
        again = (work / "learning" / "manifest.jsonl").is_file()  # an interrupted stage
        try:
            res = learn_phase(sub, cell, model, "return", work, resume=again,
                              override_certificate=override, valve_rates=valves)  # fmt: skip
        except UserError as exc:  # outside the range, refused by the limits
            tried.append({"return_bar": c, "skipped": str(exc)})
            continue
        save_result(res, work)
        mx = res.metrics["converged_mean_over_repeats_deg"]["max_error_deg"]
        per = res.metrics["floor_repeats"]["max_error_deg"]
        pairs = zip(per["alpha"], per["beta"], strict=True)
        each = [max(ea / wa, eb / wb) for ea, eb in pairs if math.isfinite(ea + eb)]
        score = float(np.median(each)) if each else math.nan  # no measured repeat: not scored
        tried.append({"return_bar": c, "max_error_deg": mx, "repeat_scores": each,
                      "score": score})  # fmt: skip
    scored = [t for t in tried if math.isfinite(t.get("score", math.nan))]
    if not scored:
        raise UserError(
            "pick_and_place.return_bar_candidates: no candidate could be learnt "
            f"({'; '.join(str(t.get('skipped')) for t in tried)})"
        )
    best = min(scored, key=lambda t: t["score"])
    keep = stiffest_tie(scored, best, pp.return_choice_significance)
    rec = {"chosen_return_bar": keep["return_bar"], "lowest_score_bar": best["return_bar"],
           "candidates": tried, "weights_deg": [wa, wb],
           "significance": pp.return_choice_significance}  # fmt: skip
    write_json(out / "choice.json", rec)
    return rec


def stiffest_tie(
    scored: list[dict[str, Any]], best: dict[str, Any], level: float
) -> dict[str, Any]:
    """The largest candidate whose repeats are not significantly worse than ``best``'s.

    Each candidate's ``p_vs_lowest`` (the one-sided Mann–Whitney p-value of H₁: ``best``'s
    repeat scores are lower) is written into its record; ``best`` itself is kept when no
    larger candidate qualifies, when ``level`` is 0, or when so few repeats are measured that
    no p-value can fall below ``level``.
    """
    from scipy.stats import mannwhitneyu

    keep = best
    b = best["repeat_scores"]
    for t in sorted(scored, key=lambda t: t["return_bar"]):
        if t is best or t["return_bar"] < best["return_bar"]:
            continue
        r = t["repeat_scores"]
        floor = 1.0 / math.comb(len(b) + len(r), len(b))  # the smallest attainable p
        if level <= 0.0 or floor >= level:
            continue
        p = float(mannwhitneyu(b, r, alternative="less").pvalue)
        t["p_vs_lowest"] = p
        if p >= level:
            keep = t
    return keep


def with_return_bar(cfg: Any, c: float) -> Any:
    """``cfg`` with ``pick_and_place.stiffness_path_bar[2]`` = ``c`` [bar]."""
    pp = cfg.pick_and_place
    path = (*pp.stiffness_path_bar[:2], float(c))
    new = pp.model_copy(update={"stiffness_path_bar": path})
    return cfg.model_copy(update={"pick_and_place": new})


def chosen(cfg: Any, run_dir: Path) -> Any:
    """``cfg`` with the coefficient of ``RUN/return_path/choice.json`` (as it is without one)."""
    f = run_dir / "return_path" / "choice.json"
    if cfg.pick_and_place.return_bar_candidates is None or not f.is_file():
        return cfg
    return with_return_bar(cfg, float(json.loads(f.read_text())["chosen_return_bar"]))
