"""Samples/s of vl_volpath vs volpath by hand: python tools/integrator_speed.py SCENE IMAGE SPP [REPEATS]
(primal, single and multiple, a warm-up render of each first, the two interleaved, median)."""
import sys, time, statistics
sys.path.insert(0, ".")
from reference import variant; variant.choose()
import mitsuba as mi, drjit as dr, numpy as np, scenes
from reference.translate import scene_dict
name = sys.argv[1]; res = int(sys.argv[2]); spp = int(sys.argv[3]); reps = int(sys.argv[4]) if len(sys.argv) > 4 else 3
sc = scenes.load(name).with_({"camera.resolution": [res, res]})
g = sc.optical()
print(name, res, spp, "grid", g.sigma_t.shape, "threads", dr.thread_count(), flush=True)
for depth, mode in ((2, "single"), (-1, "multiple")):
    objs = {n: mi.load_dict(scene_dict(sc, g, depth, spp, 64, "scene", n)) for n in ("volpath", "vl_volpath")}
    for n, s in objs.items():
        mi.render(s, seed=100, spp=spp); dr.sync_thread()     # warm-up (JIT)
    times = {n: [] for n in objs}
    means = {n: [] for n in objs}
    for r in range(reps):
        for n, s in objs.items():           # interleaved, so load from other work hits both
            t = time.perf_counter(); img = mi.render(s, seed=r, spp=spp); dr.sync_thread()
            times[n].append(time.perf_counter() - t); means[n].append(float(np.mean(np.array(img)[..., :3])))
    rate = {n: res * res * spp / statistics.median(t) for n, t in times.items()}
    print(mode, {n: f"{rate[n]/1e6:.3f} M samples/s (median {statistics.median(times[n]):.2f}s, mean {np.mean(means[n]):.4f})" for n in objs},
          f"vl/volpath = {rate['vl_volpath']/rate['volpath']:.2f}", flush=True)
