"""The claims of the Sequential Adversarial Learning report, as comparisons of presets, and their verdicts.

A comparison says one weighted sum of presets' means (``lower``) is below
another (``higher``) in an error metric (lower is better). Its verdict looks at
the difference ``higher − lower`` with the presets' weights combined: "holds"
when it exceeds its spread (the sum of |weight| × spread over the presets, so
for two presets the intervals mean ± spread are disjoint in the claimed
direction), "does not hold" when it is below minus its spread, "within noise"
otherwise; "not run" when a preset was not trained, "not measured" when a value
is missing, "one seed" when no spread was measured (docs/ablation.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

from savo.util.tables import format_number, is_number

Side = Tuple[Tuple[str, float], ...]
#: ``{preset: {column key: (mean, spread)}}``, the statistics the verdicts read.
Stats = Mapping[str, Mapping[str, Tuple[Optional[float], Optional[float]]]]

#: The claims by letter, as the report makes them.
CLAIMS: Dict[str, str] = {
    "a": "flow code + LSTM improves depth over SfMLearner",
    "b": "flow code + LSTM improves pose over SfMLearner",
    "c": "a GAN improves depth",
    "d": "PatchGAN beats WGAN",
    "e": "removing the LSTM hurts pose most",
    "f": "the trajectory term helps pose",
}
#: The claims' metrics: ``snippet_ate`` is compared on each test sequence (key ``snippet_ate_<seq>``).
METRICS = {"abs_rel": "Abs Rel", "snippet_ate": "5-frame ATE"}
VERDICTS = ("holds", "does not hold", "within noise", "not run", "not measured", "one seed")


@dataclass(frozen=True)
class Comparison:
    """``lower`` is claimed below ``higher`` in ``metric`` (a key of METRICS); each side is ((preset, weight), ...)."""

    claim: str
    label: str
    metric: str
    lower: Side
    higher: Side

    def presets(self) -> List[str]:
        return list(dict.fromkeys(p for p, _ in self.lower + self.higher))


def _pair(claim: str, better: str, worse: str, metric: str) -> Comparison:
    return Comparison(claim, f"{better} vs {worse}", metric, ((better, 1.0),), ((worse, 1.0),))


_NO_LSTM = (("flow-wgan", 1.0), ("flow-lstm-wgan", -1.0))  # the ATE lost by removing the LSTM
COMPARISONS: Tuple[Comparison, ...] = (
    _pair("a", "flow-lstm", "sfmlearner", "abs_rel"),
    _pair("b", "flow-lstm", "sfmlearner", "snippet_ate"),
    _pair("c", "flow-lstm-wgan", "flow-lstm", "abs_rel"),
    _pair("c", "flow-lstm-patchgan", "flow-lstm", "abs_rel"),
    _pair("d", "flow-lstm-patchgan", "flow-lstm-wgan", "abs_rel"),
    _pair("d", "flow-lstm-patchgan", "flow-lstm-wgan", "snippet_ate"),
    _pair("d", "full", "flow-lstm-wgan-tc", "abs_rel"),
    _pair("d", "full", "flow-lstm-wgan-tc", "snippet_ate"),
    Comparison("e", "loss without the LSTM (flow-wgan − flow-lstm-wgan) vs without the GAN "
               "(flow-lstm − flow-lstm-wgan)", "snippet_ate",
               (("flow-lstm", 1.0), ("flow-lstm-wgan", -1.0)), _NO_LSTM),
    Comparison("e", "loss without the LSTM (flow-wgan − flow-lstm-wgan) vs without the trajectory term "
               "(flow-lstm-wgan − flow-lstm-wgan-tc)", "snippet_ate",
               (("flow-lstm-wgan", 1.0), ("flow-lstm-wgan-tc", -1.0)), _NO_LSTM),
    _pair("f", "flow-lstm-wgan-tc", "flow-lstm-wgan", "snippet_ate"),
    _pair("f", "full", "flow-lstm-patchgan", "snippet_ate"),
)


def _side(side: Side, stats: Stats, key: str) -> Optional[Tuple[float, Optional[float]]]:
    """(value, spread) of a weighted sum of presets' means (spread None when one is not measured); None when a
    value is missing."""
    total, spread = 0.0, 0.0
    for preset, weight in side:
        mean, s = stats[preset].get(key, (None, None))
        if not is_number(mean):
            return None
        total = total + weight * mean
        spread = spread + abs(weight) * s if spread is not None and is_number(s) else None
    return total, spread


def judge(comparison: Comparison, stats: Stats, key: str, seeds: int) -> Dict[str, object]:
    """The verdict of ``comparison`` on column ``key`` of ``stats`` (over ``seeds`` seeds), with its figures."""
    row: Dict[str, object] = {"claim": comparison.claim, "text": CLAIMS[comparison.claim],
                              "comparison": comparison.label, "metric": key, "lower": None, "higher": None,
                              "difference": None, "difference_spread": None}
    if any(p not in stats for p in comparison.presets()):
        return {**row, "verdict": "not run"}
    lower, higher = _side(comparison.lower, stats, key), _side(comparison.higher, stats, key)
    if lower is None or higher is None:
        return {**row, "verdict": "not measured"}
    diff = higher[0] - lower[0]
    if seeds < 2:
        return {**row, "lower": list(lower), "higher": list(higher), "difference": diff, "verdict": "one seed"}
    weights: Dict[str, float] = {}  # higher − lower, each preset once
    for sign, side in ((-1.0, comparison.lower), (1.0, comparison.higher)):
        for preset, w in side:
            weights[preset] = weights.get(preset, 0.0) + sign * w
    spread = sum(abs(w) * stats[p][key][1] for p, w in weights.items())
    if diff > spread:
        verdict = "holds"
    elif diff < -spread:
        verdict = "does not hold"
    else:
        verdict = "within noise"
    return {**row, "lower": list(lower), "higher": list(higher), "difference": diff, "difference_spread": spread,
            "verdict": verdict}


def judge_all(stats: Stats, seqs: Sequence[str], seeds: int) -> List[Dict[str, object]]:
    """Every comparison of COMPARISONS (pose ones once per test sequence in ``seqs``), judged."""
    rows = []
    for comparison in COMPARISONS:
        keys = [f"{comparison.metric}_{s}" for s in seqs] if comparison.metric == "snippet_ate" else [comparison.metric]
        rows += [judge(comparison, stats, key, seeds) for key in keys]
    return rows


def _figure(pair: Optional[Sequence[Optional[float]]]) -> str:
    if pair is None:
        return ""
    return format_number(pair[0]) + (f" ± {format_number(pair[1])}" if is_number(pair[1]) else "")


def claims_table(rows: Sequence[Mapping[str, object]]) -> str:
    """A Markdown table of :func:`judge_all`'s rows: claim, comparison, metric, both figures, difference, verdict."""
    lines = ["| claim | comparison | metric | expected lower | expected higher | difference | verdict |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        key = str(r["metric"])
        prefix = "snippet_ate_"
        name = f"{METRICS['snippet_ate']} {key[len(prefix):]}" if key.startswith(prefix) else METRICS[key]
        diff = None if r["difference"] is None else (r["difference"], r["difference_spread"])
        lines.append(f"| ({r['claim']}) {r['text']} | {r['comparison']} | {name} | {_figure(r['lower'])} | "
                     f"{_figure(r['higher'])} | {_figure(diff)} | {r['verdict']} |")
    return "\n".join(lines)
