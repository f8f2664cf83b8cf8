"""A chart file with one specular tile's material swapped for a database material, in place
(the same rectangle, so the layout and the markers stay).

usage: swap_chart.py CHART.json OLD NEW OUT.json   (e.g. src/pocketrefl/data/default_chart.json
chrome-steel black-obsidian chart.json)
"""

import copy
import json
import sys

from pocketrefl.chart import load_chart

src, old, new, out = sys.argv[1:5]
chart = json.load(open(src))
tiles = [t for t in chart["tiles"] if t["name"] == old]
if len(tiles) != 1:
    sys.exit(f"{src}: no single tile named {old!r}")
db = {m["name"]: m for m in json.load(open("src/pocketrefl/data/materials.json"))["materials"]}
tiles[0].update(name=new, brdf=copy.deepcopy(db[new]["brdf"]), source=db[new]["source"])
chart["name"] = f"{chart['name']}-{new}-for-{old}"
json.dump(chart, open(out, "w"), indent=1)
load_chart(out)  # the swapped chart is a valid chart file
print(out, [t["name"] for t in chart["tiles"]])
