/*
 * keep_shift.so: an LD_PRELOAD experiment on IPOPT 3.11.9's inertia correction
 * (issue 15; README, "Where the solver time goes", session 20). Since solve
 * version 12 the pipeline's chain solves apply the same rule through the binary's
 * own definition (src/ocp/hessian_shift.rs), which gives this library's bits
 * (session 27); the library stays for preloading into other IPOPT programs.
 *
 * Every new primal-dual matrix is first factored without a Hessian shift
 * (delta_x = 0), also when the previous matrix needed one; over subject 1's 16
 * chain items 38 % of the exact-Hessian factorizations' time went to matrices
 * refused for their inertia. With this library preloaded, a matrix after a shifted
 * one starts from the shift IPOPT itself tries after a refused unshifted trial,
 * max(delta_min, delta_last * kappa_minus), by letting the handler's own
 * get_deltas_for_wrong_inertia choose it; below KEEP_SHIFT_FLOOR (default 1e-8;
 * 0 turns the rule off) it starts unshifted, as IPOPT does.
 *
 * The override takes the place of PDPerturbationHandler::ConsiderNewSystem (a
 * virtual member whose vtable entry binds by symbol, so a preloaded definition
 * wins) and calls the real one first (dlsym(RTLD_NEXT)). The declarations below
 * only name the members libipopt exports; no field of the class is touched.
 *
 * Build and use:
 *   make -C tools/ipopt
 *   LD_PRELOAD=$PWD/tools/ipopt/keep_shift.so midsole run ...
 * With KEEP_SHIFT_LOG=/tmp/k each process appends "previous-shift first-shift"
 * per matrix to /tmp/k.<pid>. The worker processes inherit the variables.
 */
#include <cstdio>
#include <cstdlib>
#include <dlfcn.h>
#include <unistd.h>

namespace Ipopt {
// The exported members this override calls, by their mangled names; the real
// class has more (all left alone).
class PDPerturbationHandler {
public:
    bool ConsiderNewSystem(double &dx, double &ds, double &dc, double &dd);
    void CurrentPerturbation(double &dx, double &ds, double &dc, double &dd);
    bool get_deltas_for_wrong_inertia(double &dx, double &ds, double &dc, double &dd);
};
} // namespace Ipopt

namespace {
using ConsiderFn = bool (*)(Ipopt::PDPerturbationHandler *, double &, double &, double &, double &);

// IPOPT's default perturb_dec_fact (kappa_w^-), which midsole does not change.
constexpr double kDecrease = 1.0 / 3.0;

struct Settings {
    ConsiderFn real = nullptr;
    double floor = 1e-8;
    FILE *log = nullptr;
};

Settings &settings() {
    static Settings s = [] {
        Settings t;
        t.real = reinterpret_cast<ConsiderFn>(
            dlsym(RTLD_NEXT, "_ZN5Ipopt21PDPerturbationHandler17ConsiderNewSystemERdS1_S1_S1_"));
        if (!t.real) {
            std::fprintf(stderr, "keep_shift: no ConsiderNewSystem after this library\n");
            std::abort();
        }
        if (const char *f = std::getenv("KEEP_SHIFT_FLOOR")) t.floor = std::atof(f);
        if (const char *l = std::getenv("KEEP_SHIFT_LOG")) {
            char path[4096];
            std::snprintf(path, sizeof path, "%s.%d", l, static_cast<int>(getpid()));
            t.log = std::fopen(path, "a");
        }
        return t;
    }();
    return s;
}
} // namespace

bool Ipopt::PDPerturbationHandler::ConsiderNewSystem(double &dx, double &ds, double &dc, double &dd) {
    Settings &s = settings();
    // The shift of the previous matrix, before the real call replaces it.
    double prev_x, prev_s, prev_c, prev_d;
    CurrentPerturbation(prev_x, prev_s, prev_c, prev_d);
    bool ok = s.real(this, dx, ds, dc, dd);
    if (ok && dx == 0.0 && prev_x > 0.0 && s.floor > 0.0 && prev_x * kDecrease >= s.floor) {
        // The real call left delta_x_curr_ = 0 and delta_x_last_ = prev_x, so this
        // picks max(delta_min, prev_x * kappa_minus), as after a refused trial.
        ok = get_deltas_for_wrong_inertia(dx, ds, dc, dd);
    }
    if (s.log) std::fprintf(s.log, "%.3e %.3e\n", prev_x, dx);
    return ok;
}
