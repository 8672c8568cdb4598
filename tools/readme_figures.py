"""The README's table of the shipped model, generated from the evaluation record in its manifest
(`freemotion eval --embed`), so that the figures the README shows are the bundle's own: a test keeps the
README's copy equal to this.

    python tools/readme_figures.py          # rewrites the table in README.md
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from export.bundle import verify_bundle  # noqa: E402
from service.settings import DEFAULT_BUNDLE  # noqa: E402

README = ROOT / "README.md"
BEGIN, END = "<!-- the shipped model's figures: python tools/readme_figures.py -->", "<!-- end of the figures -->"


def figure(cell: dict) -> str:
    return f"{cell['mean']:.3f} ±{cell['ci95']:.3f}"


def probe_rate(probes: list[dict], single: bool) -> str:
    chosen = [p for p in probes if (p["persons"] == 1) == single]
    return f"{100 * sum(p['passes'] for p in chosen) / sum(p['trials'] for p in chosen):.1f} %"


def figures_table(bundle=DEFAULT_BUNDLE) -> str:
    """The table of the bundle's evaluation: R-precision top-1 and FID of single persons and pairs (Real
    in the header), the motion goals met in the corpus's wording and in verbs it never uses, and the
    probes' pass rates."""
    record = verify_bundle(bundle).eval
    if record is None:
        raise SystemExit(f"{bundle} has no evaluation record: run freemotion eval --embed on it")
    single, pair = record["single"]["rows"], record["pair"]["rows"]
    model = next(name for name in single if name != "Real")

    def met(part: str) -> str:
        return f"{sum(row['met'] for row in record[part])} of {len(record[part])}"

    real = lambda key: f"{single['Real'][key]['mean']:.3f} / {pair['Real'][key]['mean']:.3f}"  # noqa: E731
    return "\n".join(
        [
            f"| set | R-precision top-1 (Real {real('r_precision_top1')}) | FID (Real {real('fid')}) "
            "| motion goals met | unseen wording: goals met | probes pass |",
            "|---|---|---|---|---|---|",
            f"| single person | {figure(single[model]['r_precision_top1'])} | {figure(single[model]['fid'])} | "
            f"{met('motion')} | {met('unseen')} | {probe_rate(record['probes'], True)} |",
            f"| two persons | {figure(pair[model]['r_precision_top1'])} | {figure(pair[model]['fid'])} | | | "
            f"{probe_rate(record['probes'], False)} |",
        ]
    )


def with_figures(readme: str, table: str) -> str:
    """The README with its figures block replaced by `table`."""
    pattern = re.compile(re.escape(BEGIN) + r"\n.*?\n" + re.escape(END), re.S)
    if not pattern.search(readme):
        raise SystemExit(f"README.md has no figures block ({BEGIN} ... {END})")
    return pattern.sub(lambda _: f"{BEGIN}\n{table}\n{END}", readme)


if __name__ == "__main__":
    README.write_text(with_figures(README.read_text(), figures_table()))
    print(f"wrote the figures of {DEFAULT_BUNDLE} into {README}")
