"""The paper's Figure 4 in a few lines: the four view tasks of Appendix I, and Section 4's statements checked.

Each task steps the caption's increment (translate-gaze [±1, ±1, 0, 0, 0, 0] mm, zoom-gaze
[0, 0, ±1, 0, 0, 0] mm, rotate-view [0, 0, 0, 0, 0, ±0.01] rad, pivot-gaze [0, 0, 0, ±0.01, ±0.01, 0]
rad) 20 times out and 20 back. The figure has the commanded (thin) and actual (thick) gaze motion and
the fulcrum's motion (dashed); the statements are the ones Section 4 makes of the figure (only
rotate-view is exact, the fulcrum's x and y stay put, ...). ``hisar-fig4`` is the full tool.

    python examples/figure4.py --out out/examples
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hisar.experiments.columns import read_csv
from hisar.experiments.fig4 import CAPTION_INCREMENTS, DEFAULT_DT, DEFAULT_STEPS, error_table, plot, run_task, write_csv
from hisar.experiments.section4 import check_section4


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/examples"), help="directory for the CSVs and fig4.png")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    runs = [
        run_task(mode, DEFAULT_STEPS, DEFAULT_DT, lambda_error=0.0, open_loop=False, solver="daqp")
        for mode in CAPTION_INCREMENTS
    ]
    plot(runs, args.out / "fig4.png")
    columns = {}
    for run in runs:  # the statements are judged from the CSV, as hisar-fig4 writes it
        write_csv(run, args.out / f"{run.mode}.csv")
        columns[run.mode.value] = read_csv(args.out / f"{run.mode}.csv")
    print(error_table(columns))
    for check in check_section4(columns):
        print(f"[{'PASS' if check.passed else 'FAIL'}] {check.statement}: {check.evidence}")
    print(f"wrote {args.out / 'fig4.png'}")


if __name__ == "__main__":
    main()
