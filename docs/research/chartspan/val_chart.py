"""The validation's main case (1280 x 720 x 900, 130 materials, 128^2) with another chart file.

usage: val_chart.py CHART.json OUT [VARIANT,VARIANT...]   (default: paper,local+bound)

The chart is what the capture is simulated with (pocketrefl.chart.load_chart's default swapped
for the run); VARIANTS gains 'local+bound+drawn', the project's variant with the paper's
candidate neighbourhoods, for the attribution of the two changes.
"""

import sys
from pathlib import Path

import pocketrefl.chart as C
import pocketrefl.validate.protocol as P

chart_path, out = sys.argv[1], sys.argv[2]
variants = sys.argv[3].split(",") if len(sys.argv) > 3 else ["paper", "local+bound"]
orig = C.load_chart
C.load_chart = lambda path=None: orig(path if path is not None else chart_path)
orig_plan = P.plan


def plan(quick=False, parts=P.PARTS, variants_=None):
    cases = orig_plan(quick, ["main"])
    cases[0].variants = variants
    return cases


P.plan = plan
P.VARIANTS["local+bound+drawn"] = {
    "references": "local",
    "clipped": "bound",
    "neighbourhoods": "drawn",
}
P.run_validation(out, parts=["main"], progress=False, json_path=Path(out) / "v.json")
