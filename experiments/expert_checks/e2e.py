"""plmr expert evaluate --policy planner --policy bc on a cold cache with a small imitation config."""
import json, os, sys, tempfile, time
if __name__ == "__main__":
    import agents, agents.imitation as im
    from plmr_cli.main import main
    small = im.ImitationConfig(episodes=40, dagger_rounds=3, dagger_episodes=8)
    im.ImitationConfig = lambda: small
    extra = sys.argv[1:]
    cache = tempfile.mkdtemp(prefix="e2e_", dir="/tmp/h3")
    t0 = time.perf_counter(); c0 = os.times()
    rc = main(["expert", "evaluate", "--policy", "planner", "--policy", "bc", "--episodes", "20", "--cache", cache,
               "--out", cache + "/r.json"] + extra)
    T = time.perf_counter() - t0; c = os.times()
    r = json.load(open(cache + "/r.json"))
    bc = r["policies"]["bc"]["imitation"]
    forests = [f for f in os.listdir(cache + "/expert") if f.startswith("forest")]
    print(f"{agents.__file__.split('/')[2]} {' '.join(extra) or '(no --workers)'}: rc {rc}, wall {T:.1f} s, cpu self {c.user + c.system - c0.user - c0.system:.1f} s "
          f"+ children {c.children_user + c.children_system - c0.children_user - c0.children_system:.1f} s; load {os.getloadavg()[0]:.1f}; "
          f"D {bc['dataset_samples']} samples; planner success {r['policies']['planner']['success_rate']}, bc {r['policies']['bc']['success_rate']}; "
          f"dagger {[d['samples'] for d in bc['dagger']]}; forest files {len(forests)}", flush=True)
