"""The hold-out case re-simulated with another sensor, then lightfit_variants.py on it.

usage: sensor_variants.py NAME "dict(full_well=1e9, read_noise=0.0)" "dict();dict(data_weight=1.0)"
(the capture goes to /tmp/lightfit/caps/NAME, the ends to /tmp/lightfit/ends_NAME.pkl)
"""
import sys, time
from pathlib import Path
import pocketrefl.validate.protocol as P
import pocketrefl.simulate.sensor as S
name, sensor_kw = sys.argv[1], eval(sys.argv[2])
variants = sys.argv[3] if len(sys.argv) > 3 else "dict()"
Real = S.Sensor
def Sensor(**kw):
    kw.update(sensor_kw); return Real(**kw)
S.Sensor = Sensor  # simulate_case imports it at call time
case = [c for c in P.plan(parts=["holdout"]) if c.name == "holdout"][0]
folder = Path(f"/tmp/lightfit/caps/{name}")
t0 = time.time()
P.simulate_case(case, folder, progress=False)
print("simulated", f"{time.time()-t0:.0f}s", flush=True)
sys.argv = ["lightfit_variants.py", str(folder), variants, f"/tmp/lightfit/ends_{name}.pkl"]
exec(open(Path(__file__).with_name("lightfit_variants.py")).read())
