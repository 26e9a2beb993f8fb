#!/usr/bin/env python3
"""The collision planner's plan-grid problem as one NLP, solved by IPOPT (through CasADi):
the independent reference optimum of `tests/tests/plan_grid_optimum.rs`.

Written from the problem's statement (the module docs of host_planner::problems::collision),
not from the planner's code: the same rows on the same grid, each stated exactly instead of
linearised — the drag effort, the tube's sound exponential step at the four corners of each
interval, the speed rows with the velocity bump and the neighbours' tube, the actuator row
with the feedback bound of the boundary-layer controller, the obstacles with the chord
clearance. The drag model only (`r'' = g - C_d |r'| r' + u + d` in M outputs), with an
optional diagonal input-gain bound.

    python3 plan_grid_nlp.py problem.json solution.json

problem.json: the scenario's values, the planner's local tightening per knot, a start (the
planner's iterate, so that IPOPT stays on the same side of every obstacle) and "local" (true:
the optimum of the start's own basin, IPOPT started with a tiny barrier parameter).
solution.json: {"success", "status", "cost", "iterations", "r", "v", "a", "alpha"}.
"""
import json
import sys

import casadi as ca


def solve(p):
    n = p["intervals"]
    n1 = n + 1
    m = len(p["r0"])
    dt = p["dt"]
    lam, eta, dist = p["lambda"], p["eta"], p["disturbance_bound"]
    c_hat, c_tilde = p["c_hat"], p["c_tilde"]
    delta_b = p["input_gain_bound"]
    eps = p["norm_smoothing"]
    g = p["gravity"]
    lo, hi, rate = p["alpha_lo"], p["alpha_hi"], p["alpha_rate_max"]
    tight = p["tightening"]

    opti = ca.Opti()
    R = opti.variable(m, n1)
    V = opti.variable(m, n1)
    A = opti.variable(m, n1)
    AL = opti.variable(m, n1)
    PHI = opti.variable(m, n1)
    OM = opti.variable(m, n1)
    MAG = opti.variable(m, n1)  # m >= |v|
    BUMP = opti.variable(m, n1)  # the velocity bump between knots
    B = opti.variable(m, n1)  # the feedback terms
    Q = opti.variable(m, n1) if delta_b > 0 else None  # q >= |u*|

    def norm(x):
        return ca.sqrt(ca.sumsqr(x) + 1e-16)

    def effort(k):
        v = V[:, k]
        return A[:, k] + c_hat * norm(v) * v

    def forcing(k, i):
        w = c_tilde * ca.sqrt(ca.sumsqr(V[:, k]) + eps * eps) * MAG[i, k] + dist + eta
        if Q is not None:
            w = w + delta_b * Q[i, k]
        return w

    def feedback(k, l):
        # b = λε + G(V + αΦ + Δ_B(V + λε)), ε = Φ + λΩ, V_i = (Ĉ + θ̃)((‖v‖ + ‖ε‖)ε_i + ‖ε‖ m_i),
        # G = 1/(1 − Δ_B) for a diagonal Δ_B.
        e = PHI[:, l] + lam * OM[:, l]
        nv, ne = norm(V[:, k]), norm(e)
        var = (c_hat + c_tilde) * ((nv + ne) * e + ne * MAG[:, k])
        gain = var + AL[:, l] * PHI[:, l]
        return lam * e + (gain + delta_b * (var + lam * e)) / (1.0 - delta_b)

    cost = 0
    for k in range(n1):
        cost += dt * (p["weight_effort"] * ca.sumsqr(effort(k)) + p["weight_alpha"] * ca.sumsqr(AL[:, k] - lo))
    cost += p["weight_alpha_final"] * ca.sumsqr(AL[:, n] - lo)
    opti.minimize(cost)

    # Dynamics (the spline's knot rows) and boundary states.
    for k in range(n):
        opti.subject_to(R[:, k + 1] == R[:, k] + dt * V[:, k] + dt * dt * (2 * A[:, k] + A[:, k + 1]) / 6)
        opti.subject_to(V[:, k + 1] == V[:, k] + dt * (A[:, k] + A[:, k + 1]) / 2)
    opti.subject_to(R[:, 0] == p["r0"])
    opti.subject_to(V[:, 0] == p["v0"])
    opti.subject_to(R[:, n] == p["rf"])
    opti.subject_to(V[:, n] == p["vf"])
    if p.get("a0") is not None:
        opti.subject_to(A[:, 0] == p["a0"])
    # Tube: the sound step at the four corners, the error bound at two, the start.
    opti.subject_to(PHI[:, 0] == p["phi0"])
    opti.subject_to(OM[:, 0] == p["omega0"])
    el = ca.exp(-lam * dt)
    gl = (1 - el) / lam
    for k in range(n):
        for i in range(m):
            for ka in (k, k + 1):
                a = AL[i, ka]
                ea = ca.exp(-a * dt)
                for kw in (k, k + 1):
                    opti.subject_to(PHI[i, k + 1] >= ea * PHI[i, k] + forcing(kw, i) * (1 - ea) / a)
            for j in (k, k + 1):
                opti.subject_to(OM[i, k + 1] >= el * OM[i, k] + gl * PHI[i, j])
    # The speed magnitudes, the input-gain term's command magnitudes.
    opti.subject_to(ca.vec(MAG) >= ca.vec(V))
    opti.subject_to(ca.vec(MAG) >= -ca.vec(V))
    if Q is not None:
        for k in range(n1):
            u = effort(k) - ca.DM(g)
            opti.subject_to(Q[:, k] >= u)
            opti.subject_to(Q[:, k] >= -u)
    # Bandwidth.
    if p.get("alpha_fixed") is not None:
        opti.subject_to(ca.vec(AL) == p["alpha_fixed"])
    else:
        opti.subject_to(opti.bounded(lo, ca.vec(AL), hi))
        # The rate a millionth inside its limit: IPOPT meets constraints to its tolerance
        # (1e-8), and the certificate checks the limit itself.
        step = rate * dt * (1 - 1e-6)
        for k in range(n):
            opti.subject_to(opti.bounded(-step, AL[:, k + 1] - AL[:, k], step))
        if p.get("alpha0") is not None:
            opti.subject_to(AL[:, 0] == p["alpha0"])
    # Speed (Corollary 2) with the bump and the neighbours' tube; actuator with the
    # feedback bound; obstacles with the chord clearance.
    for k in range(n1):
        nb = [l for l in (k - 1, k, k + 1) if 0 <= l < n1]
        for j in (k - 1, k):
            if 0 <= j and j + 1 < n1:
                d = (A[:, j + 1] - A[:, j]) * dt / 8
                opti.subject_to(BUMP[:, k] >= d)
                opti.subject_to(BUMP[:, k] >= -d)
        vmax = p["speed_max"] - tight["speed"][k]
        for l in nb:
            opti.subject_to(MAG[:, k] + BUMP[:, k] + PHI[:, l] + lam * OM[:, l] <= vmax)
            opti.subject_to(B[:, k] >= feedback(k, l))
        opti.subject_to(norm(effort(k)) + norm(B[:, k]) <= p["u_max"] - tight["actuator"][k])
        for o in p["obstacles"]:
            h = ca.DM(o["shape"])
            c = ca.DM(o["center"])
            dist_c = norm(h * (R[:, k] - c))
            tube = norm(h * OM[:, k])
            flat = sum(1 for x in o["shape"] if x != 0) <= 1
            sag = 0
            if not flat:
                rho = o["radius"] + tube
                chord = norm(h * V[:, k]) * dt
                sag = ca.sqrt(rho * rho + chord * chord / 4) - rho
            opti.subject_to(dist_c - o["radius"] - tight["clearance"][k] - sag >= tube)

    s = p["start"]
    opti.set_initial(R, ca.DM(s["r"]).T)
    opti.set_initial(V, ca.DM(s["v"]).T)
    opti.set_initial(A, ca.DM(s["a"]).T)
    opti.set_initial(AL, ca.DM(s["alpha"]).T)
    opti.set_initial(PHI, ca.DM(s["phi"]).T)
    opti.set_initial(OM, ca.DM(s["omega"]).T)
    opti.set_initial(MAG, ca.fabs(ca.DM(s["v"]).T))
    opti.set_initial(BUMP, 0.01)
    opti.set_initial(B, 2.0)
    if Q is not None:
        opti.set_initial(Q, 10.0)
    # "local": the optimum of the start's own basin — IPOPT from the start with a barrier
    # parameter too small to push it away (the default, 0.1, moves the start into the
    # interior first, and from there IPOPT may reach another local optimum).
    extra = {}
    if p.get("local"):
        push = {k: 1e-9 for k in ("bound_push", "bound_frac", "slack_bound_push", "slack_bound_frac")}
        extra = {"mu_init": 1e-6, **push}
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": 1e-9, "max_iter": 3000, "sb": "yes", **extra})
    try:
        sol = opti.solve()
        ok = True
    except RuntimeError:
        sol = opti.debug
        ok = False
    stats = opti.stats()

    def rows(x):
        return [[float(v) for v in col] for col in sol.value(x).reshape((m, n1)).T] if m > 1 else [[float(v)] for v in sol.value(x)]

    return {
        "success": ok and stats.get("success", False),
        "status": stats.get("return_status", ""),
        "iterations": stats.get("iter_count", 0),
        "cost": float(sol.value(cost)),
        "r": rows(R),
        "v": rows(V),
        "a": rows(A),
        "alpha": rows(AL),
    }


if __name__ == "__main__":
    problem = json.load(open(sys.argv[1]))
    json.dump(solve(problem), open(sys.argv[2], "w"))
