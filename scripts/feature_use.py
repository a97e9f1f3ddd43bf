#!/usr/bin/env python3
"""Draws which observations gprl's policies use, as the paper's Fig. 4 does (Videau et al., EuroGP 2022): one row
per run directory, one cell per observation, shaded by the share of the run's Pareto front (front.json) that
reads that observation; the chosen policy's (policy.json) features are outlined, and its complexity and feature
count are written at the row's end. Standard library only, so it runs with any python3.

    scripts/feature_use.py RUN_DIR... -o docs/feature-use.svg
"""

import argparse
import html
import json
import os
import sys

CELL = 22  # px per observation cell
LABEL = 320  # px for the row label
ROW = 34  # px per row


def load(run_dir):
    """The facts of one run: environment, observation names, per-feature share of the front, chosen policy."""
    try:
        with open(os.path.join(run_dir, "front.json")) as f:
            front = json.load(f)
        with open(os.path.join(run_dir, "policy.json")) as f:
            policy = json.load(f)
    except (OSError, ValueError) as e:
        sys.exit(f"feature_use.py: {run_dir} is not a finished run ({e})")
    names = policy["obs_names"]
    # A MAP-Elites run leaves its archive beside the front.
    method = policy.get("genome", "tree")
    if os.path.exists(os.path.join(run_dir, "archive.json")):
        method += ", MAP-Elites"
    members = front["front"]
    share = [sum(name in m["features"] for m in members) / max(len(members), 1) for name in names]
    return {
        "label": f"{policy['env']['id']} ({method}, seed {front['seed']})",
        "names": names,
        "share": share,
        "chosen": set(policy["features"]),
        "complexity": policy["complexity"],
        "front": len(members),
    }


def shade(x):
    """White (0) to dark blue (1)."""
    r, g, b = (int(255 + (c - 255) * x) for c in (31, 78, 160))
    return f"rgb({r},{g},{b})"


def draw(rows):
    """The SVG document."""
    widest = max(len(r["names"]) for r in rows)
    width = LABEL + widest * CELL + 190
    height = 40 + ROW * len(rows) + 30
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" font-family="sans-serif" '
        'font-size="12">',
        '<text x="8" y="18" font-size="14">Observations used: share of the Pareto front (shade); chosen '
        "policy's features outlined</text>",
    ]
    for i, r in enumerate(rows):
        y = 34 + i * ROW
        out.append(f'<text x="8" y="{y + 15}">{html.escape(r["label"])}</text>')
        for j, (name, s) in enumerate(zip(r["names"], r["share"])):
            x = LABEL + j * CELL
            stroke = 'stroke="#d62728" stroke-width="2.5"' if name in r["chosen"] else 'stroke="#999"'
            out.append(
                f'<rect x="{x}" y="{y}" width="{CELL - 3}" height="{CELL - 3}" fill="{shade(s)}" {stroke}>'
                f"<title>{html.escape(name)}: {s:.0%} of the front"
                f"{' (chosen policy)' if name in r['chosen'] else ''}</title></rect>"
            )
        x = LABEL + widest * CELL + 8
        out.append(
            f'<text x="{x}" y="{y + 15}">complexity {r["complexity"]}, {len(r["chosen"])} of {len(r["names"])} '
            f"features</text>"
        )
    out.append(
        f'<text x="8" y="{height - 8}" fill="#555">cell j = observation j of the environment (hover for its '
        "name); front sizes: " + ", ".join(str(r["front"]) for r in rows) + "</text>"
    )
    out.append("</svg>")
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="finished run directories (front.json and policy.json)")
    ap.add_argument("-o", "--out", required=True, help="the SVG file to write")
    a = ap.parse_args()
    svg = draw([load(d) for d in a.runs])
    with open(a.out, "w") as f:
        f.write(svg)
    print(f"wrote {a.out} ({len(a.runs)} runs)")


if __name__ == "__main__":
    main()
