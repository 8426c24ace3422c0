/*
 * The third-order path filter's core in C.  Operation for operation the same arithmetic as
 * atls.core.filter3 (jerk_law, discrete_rest, the conditioning classes and PyCore3.step); that module is
 * the reference and documents every formula and every degenerate case.  The tests and a first-use check
 * prove identical bits.  It exists for speed: the Panda's control cycle runs one step per 1 ms sample.
 *
 * Identical bits need IEEE double arithmetic without contraction (a fused multiply-add rounds once where
 * Python rounds twice): pyproject.toml compiles with -ffp-contract=off; fast-math is refused here.  Every
 * Python min/max of the reference is written there as a comparison, the same one as here.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#ifdef __FAST_MATH__
#error "atls._cfilter3 must not be compiled with -ffast-math: its bits must equal the Python core's"
#endif
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#define CORE_VERSION3 1 /* atls.core.filter3.CORE_VERSION3 */

/* atls.core.pathfilter's and atls.core.filter3's constants */
static const double ACCEL_CAP = 1e9;
static const double ACCEL_LIMIT = 1e30;
static const double U_TINY = 1e-100;
static const double ZERO_MARGIN = 1e-9;
static const double V_LIMIT = 1e100;
static const double FAR = 1e100;
static const double JERK_CAP = 1e9;
static const double JERK_LIMIT = 1e40;
static const double STOP_HORIZON = 1099511627776.0; /* 2^40 */

/* ------------------------------------------------------------ atls.core.pathfilter */

static double accel_bound(double u)
{
    if (-U_TINY < u && u < U_TINY)
        return u * 0.0;
    if (ACCEL_LIMIT < u && u < INFINITY)
        return ACCEL_LIMIT;
    if (-INFINITY < u && u < -ACCEL_LIMIT)
        return -ACCEL_LIMIT;
    return u;
}

static void accel_range(double u_min, double u_max, double *lo, double *hi)
{
    double big = ACCEL_CAP;
    if (-ACCEL_LIMIT <= u_min && u_min <= -U_TINY && U_TINY <= u_max && u_max <= ACCEL_LIMIT) {
        *lo = u_min;
        *hi = u_max;
        return;
    }
    u_min = accel_bound(u_min);
    u_max = accel_bound(u_max);
    if (-INFINITY < u_min && u_min < INFINITY && fabs(u_min) > big)
        big = fabs(u_min);
    if (-INFINITY < u_max && u_max < INFINITY && fabs(u_max) > big)
        big = fabs(u_max);
    if (u_min == INFINITY)
        u_min = big;
    else if (u_min == -INFINITY)
        u_min = -big;
    if (u_max == INFINITY)
        u_max = big;
    else if (u_max == -INFINITY)
        u_max = -big;
    *lo = u_min;
    *hi = u_max;
}

static void widen_to_zero(double u_min, double u_max, double *lo, double *hi)
{
    double a = fabs(u_min), b = fabs(u_max);
    double margin = ZERO_MARGIN * (a > b ? a : b);
    margin = margin < ZERO_MARGIN ? ZERO_MARGIN : margin;
    *lo = u_min < -margin ? u_min : -margin;
    *hi = u_max > margin ? u_max : margin;
}

static void two_sum(double a, double b, double *s, double *e)
{
    double ss = a + b, bb = ss - a;
    *s = ss;
    *e = (a - (ss - bb)) + (b - bb);
}

/* ------------------------------------------------------------ atls.core.filter3: the normalised system */

static double fl(double x) { return (-INFINITY < x && x < INFINITY) ? floor(x) : x; }
static double cl(double x) { return (-INFINITY < x && x < INFINITY) ? ceil(x) : x; }

static void advance(double E, double V, double A, double J, double *e, double *v, double *a)
{
    *e = E + V + 0.5 * A + J / 6.0;
    *v = V + A + 0.5 * J;
    *a = A + J;
}

static void landing_jerks(double E, double V, double A, double *j1, double *j2, double *j3)
{
    *j1 = -E - 2.0 * V - (11.0 / 6.0) * A;
    *j2 = 2.0 * E + 3.0 * V + (7.0 / 6.0) * A;
    *j3 = -E - V - A / 3.0;
}

static void integrate(double *E, double *V, double *A, double J, double t)
{
    double e = *E, v = *V, a = *A;
    *E = e + t * (v + t * (0.5 * a + t * (J / 6.0)));
    *V = v + t * (a + t * (0.5 * J));
    *A = a + t * J;
}

static double continuous_rest(double E, double V, double A, double jn, double jp, double an, double ap)
{
    double v0, p2;
    an = A < an ? A : an;
    ap = A > ap ? A : ap;
    if (A > 0.0)
        v0 = V + A * A / (-2.0 * jn);
    else if (A < 0.0)
        v0 = V - A * A / (2.0 * jp);
    else
        v0 = V;
    if (v0 < 0.0)
        return -continuous_rest(-E, -V, -A, -jp, -jn, -ap, -an);
    if (v0 == 0.0) {
        if (A > 0.0) {
            integrate(&E, &V, &A, jn, A / -jn);
            return E;
        }
        if (A < 0.0) {
            integrate(&E, &V, &A, jp, -A / jp);
            return E;
        }
        return E;
    }
    p2 = (V + A * A / (-2.0 * jn)) / (0.5 / -jn + 0.5 / jp);
    if (p2 <= an * an) {
        double p = sqrt(p2);
        integrate(&E, &V, &A, jn, (A + p) / -jn);
        integrate(&E, &V, &A, jp, p / jp);
    } else {
        double th;
        if (A >= an)
            integrate(&E, &V, &A, jn, (A - an) / -jn);
        else
            integrate(&E, &V, &A, jp, (an - A) / jp);
        th = -(V - an * an / (2.0 * jp)) / an;
        A = an;
        integrate(&E, &V, &A, 0.0, th);
        integrate(&E, &V, &A, jp, -an / jp);
    }
    return E == E ? E : INFINITY;
}

static double run_sum(double n, double first, double slope)
{
    if (!(n > 0.0))
        return 0.0;
    return n * first + slope * (n * (n - 1.0) * 0.5);
}

static double wrun(double n, double first, double slope, double weight)
{
    double s1, s2;
    if (!(n > 0.0))
        return 0.0;
    s1 = n * (n - 1.0) * 0.5;
    s2 = s1 * (2.0 * n - 1.0) / 3.0;
    return weight * first * n + (weight * slope - first) * s1 - slope * s2;
}

static double ramp_start(double N, double d, double A, double jn, double jp, double an)
{
    double c1 = N - 1.0 + (an + d) / jp;
    double c2 = (A + d + (N - 1.0) * jp) / (jp - jn);
    double k = cl(c1 > c2 ? c1 : c2);
    k = k < 1.0 ? 1.0 : k;
    return k > N ? N : k;
}

static double descent_samples(double A, double jn, double an) { return fl((A - an) / -jn); }

static double envelope_sum(double K, double ka, double A, double jn, double an)
{
    double nl = K < ka ? K : ka, s;
    if (nl < 0.0)
        nl = 0.0;
    s = run_sum(nl, A + jn, jn);
    if (K > nl)
        s = s + (K - nl) * an;
    return s;
}

/* _family: area, weighted sum and ramp start of max(an, A + k jn, -d - (N-1-k) jp), k = 1..N-1 */
static double family(double N, double d, double A, double jn, double jp, double an, double ka, double *W,
                     double *kr_out)
{
    double kr = ramp_start(N, d, A, jn, jp, an), m = N - kr, nl, area;
    nl = kr - 1.0 < ka ? kr - 1.0 : ka;
    if (nl < 0.0)
        nl = 0.0;
    area = envelope_sum(kr - 1.0, ka, A, jn, an) - m * d - jp * (m * (m - 1.0) * 0.5);
    if (W != NULL)
        *W = (wrun(nl, A + jn, jn, N - 1.0) + wrun(kr - 1.0 - nl, an, 0.0, N - 1.0 - nl)) +
             wrun(m, -d - (m - 1.0) * jp, jp, m);
    if (kr_out != NULL)
        *kr_out = kr;
    return area;
}

static int can_stop(double N, double S, double A, double jn, double jp, double an, double ka)
{
    return N >= 1.0 && N * -jn >= A && A + N * jp >= 0.0 && family(N, jp, A, jn, jp, an, ka, NULL, NULL) <= -S;
}

static double stop_samples(double S, double A, double jn, double jp, double an, double ka)
{
    double nr = fl(-an / jp), flat, N, lo, hi, step;
    flat = (-S - run_sum(ka, A + jn, jn) + jp * (nr * (nr + 1.0) * 0.5)) / an;
    if (flat >= 0.0) {
        N = 1.0 + ka + nr + cl(flat);
    } else {
        double p2 = (S - 0.5 * A + A * A / (-2.0 * jn)) / (0.5 / -jn + 0.5 / jp);
        double p = p2 > 0.0 ? sqrt(p2) : 0.0;
        N = cl((A + p) / -jn + p / jp);
    }
    N = !(N >= 2.0) ? 2.0 : (N > STOP_HORIZON ? STOP_HORIZON : N);
    if (can_stop(N, S, A, jn, jp, an, ka)) {
        if (!can_stop(N - 1.0, S, A, jn, jp, an, ka))
            return N;
        hi = N - 1.0;
        step = 1.0;
        for (;;) {
            lo = hi - step;
            if (lo < 1.0) {
                lo = 0.0;
                break;
            }
            if (!can_stop(lo, S, A, jn, jp, an, ka))
                break;
            hi = lo;
            step = step * 2.0;
        }
    } else {
        lo = N;
        step = 1.0;
        for (;;) {
            hi = lo + step;
            if (hi > STOP_HORIZON) {
                if (!can_stop(STOP_HORIZON, S, A, jn, jp, an, ka))
                    return 0.0;
                hi = STOP_HORIZON;
                break;
            }
            if (can_stop(hi, S, A, jn, jp, an, ka))
                break;
            lo = hi;
            step = step * 2.0;
        }
    }
    while (hi - lo > 1.0) {
        double mid = fl(0.5 * (lo + hi));
        if (can_stop(mid, S, A, jn, jp, an, ka))
            hi = mid;
        else
            lo = mid;
    }
    return hi;
}

static double rest_of(double E, double V, double A, double N, double W)
{
    return E + N * V + A * (0.5 * N - 1.0 / 6.0) + W;
}

/* _stop_near: (rest, first jerk, N, d) */
static void stop_near(double E, double V, double A, double jn, double jp, double an, double *rest,
                      double *first_jerk, double *N_out, double *d_out)
{
    double S = V + 0.5 * A, ka = descent_samples(A, jn, an), N, kr, d, m, W, first;
    int i;
    N = stop_samples(S, A, jn, jp, an, ka);
    if (N == 0.0) {
        *rest = NAN;
        *first_jerk = NAN;
        *N_out = 0.0;
        *d_out = 0.0;
        return;
    }
    kr = ramp_start(N, jp, A, jn, jp, an);
    kr = kr > N - 1.0 ? N - 1.0 : kr;
    d = jp;
    for (i = 0; i < 4; i++) {
        double k2;
        m = N - kr;
        d = (S + envelope_sum(kr - 1.0, ka, A, jn, an) - jp * (m * (m - 1.0) * 0.5)) / m;
        d = d < 0.0 ? 0.0 : (d > jp ? jp : d);
        k2 = ramp_start(N, d, A, jn, jp, an);
        k2 = k2 > N - 1.0 ? N - 1.0 : k2;
        if (k2 == kr)
            break;
        kr = k2;
    }
    family(N, d, A, jn, jp, an, ka, &W, &kr);
    if (kr == 1.0)
        first = -d - (N - 2.0) * jp;
    else
        first = ka >= 1.0 ? A + jn : an;
    *rest = rest_of(E, V, A, N, W);
    *first_jerk = first - A;
    *N_out = N;
    *d_out = d;
}

/* _stop_far: (rest, first jerk, h, A') */
static void stop_far(double E, double V, double A, double jn, double jp, double an, double N, double *rest,
                     double *first_jerk, double *h_out, double *ap_out)
{
    double target = -(V + 0.5 * A), ka0 = descent_samples(A, jn, an), h = 0.0, M, apx, ka, W, kr, first;
    int i;
    if (A + family(N - 1.0, jp, A, jn, jp, an, ka0, NULL, NULL) <= target) {
        double lo = 1.0, hi = N - 1.0;
        while (hi - lo > 1.0) {
            double mid = fl(0.5 * (lo + hi));
            if (mid * A + family(N - mid, jp, A, jn, jp, an, ka0, NULL, NULL) <= target)
                lo = mid;
            else
                hi = mid;
        }
        h = lo;
    }
    M = N - h;
    apx = A;
    for (i = 0; i < 6; i++) {
        double area, nd, nxt;
        ka = descent_samples(apx, jn, an);
        area = family(M, jp, apx, jn, jp, an, ka, &W, &kr);
        nd = kr - 1.0 < ka ? kr - 1.0 : ka;
        if (nd > 0.0) {
            nxt = apx + (target - h * A - area) / nd;
        } else {
            double floor_ = -(M - 1.0) * jp;
            floor_ = an > floor_ ? an : floor_;
            nxt = (floor_ - jn) + (target - h * A - area);
        }
        nxt = nxt < A ? A : (nxt > A - jn ? A - jn : nxt);
        if (nxt == apx)
            break;
        apx = nxt;
    }
    ka = descent_samples(apx, jn, an);
    {
        double area = h * A + family(M, jp, apx, jn, jp, an, ka, &W, &kr);
        if (!(fabs(area - target) <= 1e-9 * (fabs(target) + fabs(area)))) {
            *rest = NAN;
            *first_jerk = NAN;
            *h_out = h;
            *ap_out = apx;
            return;
        }
    }
    *rest = rest_of(E, V, A, N, A * (h * N - h * (h + 1.0) * 0.5) + W);
    if (h >= 1.0)
        first = A;
    else if (kr == 1.0)
        first = -(M - 1.0) * jp;
    else
        first = ka >= 1.0 ? apx + jn : an;
    *first_jerk = first - A;
    *h_out = h;
    *ap_out = apx;
}

static double peak(double V, double A, double h, double apx, double jn, double jp, double an, double N, double d)
{
    double top, nz, k, nxt, ramp, v2;
    if (!(A > 0.0))
        return V;
    top = V + h * A;
    nz = apx > 0.0 ? cl(apx / -jn) - 1.0 : 0.0;
    if (nz >= 1.0) {
        double v1 = V + 0.5 * A + h * A + run_sum(nz - 1.0, apx + jn, jn) + 0.5 * (apx + nz * jn);
        top = v1 > top ? v1 : top;
    }
    k = h + nz + 1.0;
    nxt = apx + (nz + 1.0) * jn;
    ramp = -d - (N - 1.0 - k) * jp;
    nxt = an > nxt ? an : nxt;
    nxt = ramp > nxt ? ramp : nxt;
    v2 = V + 0.5 * A + h * A + run_sum(nz, apx + jn, jn) + 0.5 * nxt;
    return v2 > top ? v2 : top;
}

typedef struct {
    double sign, E, V, A, jn, jp, an, N, rest, first, d;
} Stop;

static void stop_of(double E, double V, double A, double jn, double jp, double an, double ap, Stop *st)
{
    double S, K, r0;
    an = A < an ? A : an;
    ap = A > ap ? A : ap;
    S = V + 0.5 * A;
    if (A > 0.0) {
        K = fl(A / -jn);
        r0 = run_sum(K, A + jn, jn);
    } else if (A < 0.0) {
        K = fl(-A / jp);
        r0 = run_sum(K, A + jp, jp);
    } else {
        K = 0.0;
        r0 = 0.0;
    }
    if (-S < r0) {
        st->sign = 1.0;
        st->E = E, st->V = V, st->A = A, st->jn = jn, st->jp = jp, st->an = an;
        stop_near(E, V, A, jn, jp, an, &st->rest, &st->first, &st->N, &st->d);
        return;
    }
    if (-S > r0) {
        st->sign = -1.0;
        st->E = -E, st->V = -V, st->A = -A, st->jn = -jp, st->jp = -jn, st->an = -ap;
        stop_near(-E, -V, -A, -jp, -jn, -ap, &st->rest, &st->first, &st->N, &st->d);
        return;
    }
    st->sign = 1.0;
    st->E = E, st->V = V, st->A = A, st->jn = jn, st->jp = jp, st->an = an;
    st->N = 0.0;
    st->d = 0.0;
    if (A == 0.0) {
        st->rest = E;
        st->first = 0.0;
        return;
    }
    {
        double N = K + 1.0, slope = A > 0.0 ? jn : jp;
        st->rest = rest_of(E, V, A, N, wrun(K, A + slope, slope, N - 1.0));
        st->first = K >= 1.0 ? slope : -A;
    }
}

static void oriented_rest(const Stop *st, double E, double V, double A, double jn, double jp, double an, double ap,
                          double *rest, double *first_jerk)
{
    double r = st->sign * st->rest, f = st->sign * st->first;
    if (f != f) {
        r = continuous_rest(E, V, A, jn, jp, an, ap);
        f = st->sign > 0.0 ? jn : jp;
    }
    *rest = r == r ? r : st->sign * INFINITY;
    *first_jerk = f;
}

static void discrete_rest(double E, double V, double A, double jn, double jp, double an, double ap, double *rest,
                          double *first_jerk)
{
    Stop st;
    stop_of(E, V, A, jn, jp, an, ap, &st);
    oriented_rest(&st, E, V, A, jn, jp, an, ap, rest, first_jerk);
}

static double long_landing(const Stop *st, double vn, double vp, double rv, double ra, double an0)
{
    double far, far_first, h, apx, top, top2, low, lo_v, hi_v, drift, lam;
    if (!(st->N >= 2.0 && st->rest <= 0.0 && st->an == an0))
        return NAN;
    stop_far(st->E, st->V, st->A, st->jn, st->jp, st->an, st->N, &far, &far_first, &h, &apx);
    if (!(far >= 0.0))
        return NAN;
    top = peak(st->V, st->A, h, apx, st->jn, st->jp, st->an, st->N, st->jp);
    top2 = peak(st->V, st->A, 0.0, st->A, st->jn, st->jp, st->an, st->N, st->d);
    top = top2 > top ? top2 : top;
    low = st->V < 0.0 ? st->V : 0.0;
    if (st->sign > 0.0) {
        lo_v = low;
        hi_v = top;
    } else {
        lo_v = -top;
        hi_v = -low;
    }
    drift = st->N * ra;
    lo_v = lo_v + rv + (drift < 0.0 ? drift : 0.0);
    hi_v = hi_v + rv + (drift > 0.0 ? drift : 0.0);
    if (!(vn <= lo_v && hi_v <= vp))
        return NAN;
    lam = !(far > st->rest) ? 0.0 : -st->rest / (far - st->rest);
    return st->sign * (st->first + lam * (far_first - st->first));
}

static double rest_after(double E, double V, double A, double J, double jn, double jp, double ean, double eap)
{
    double e, v, a, r, f;
    advance(E, V, A, J, &e, &v, &a);
    discrete_rest(e, v, a, jn, jp, ean, eap, &r, &f);
    return r;
}

/* ------------------------------------------------------------ the velocity tests */

static double velocity_ceiling(double V, double A, double c, double vp)
{
    double q0 = V + 0.5 * A - vp;
    if (q0 <= 0.0)
        return -2.0 * c * q0 / (0.5 * c + sqrt(0.25 * c * c - 2.0 * c * q0));
    return 2.0 * (vp - V) - A;
}

static double velocity_landing(double V, double A, double target, double jn, double jp, double an, double ap,
                               double vn, double vp)
{
    double j1, j2, a1, v1;
    if (!(an <= 0.0 && 0.0 <= ap))
        return NAN;
    j1 = target - V - 1.5 * A;
    j2 = -A - j1;
    a1 = A + j1;
    v1 = V + A + 0.5 * j1;
    if (jn <= j1 && j1 <= jp && jn <= j2 && j2 <= jp && an <= a1 && a1 <= ap && vn <= v1 && v1 <= vp)
        return j1;
    return NAN;
}

static double descent_peak(double V, double A, double jn, double an)
{
    double nz, top, nxt, v2;
    if (!(A > 0.0))
        return V;
    nz = cl(A / -jn) - 1.0;
    top = V;
    if (nz >= 1.0) {
        double v1 = V + 0.5 * A + run_sum(nz - 1.0, A + jn, jn) + 0.5 * (A + nz * jn);
        top = v1 > top ? v1 : top;
    }
    nxt = A + (nz + 1.0) * jn;
    nxt = an > nxt ? an : nxt;
    v2 = V + 0.5 * A + run_sum(nz, A + jn, jn) + 0.5 * nxt;
    return v2 > top ? v2 : top;
}

static double ceiling(double V, double A, double jn, double an, double vp)
{
    double top = velocity_ceiling(V, A, -jn, vp), good, bad;
    int i;
    if (!(an < 0.0 && descent_peak(V + 0.5 * (A + top), top, jn, an) > vp))
        return top;
    good = 2.0 * (vp - V) - A;
    good = good > 0.0 ? 0.0 : good;
    bad = top;
    for (i = 0; i < 100; i++) {
        double mid = 0.5 * (good + bad);
        if (mid == good || mid == bad)
            break;
        if (descent_peak(V + 0.5 * (A + mid), mid, jn, an) > vp)
            bad = mid;
        else
            good = mid;
    }
    return good;
}

static void velocity_range(double V, double A, double jn, double jp, double an, double ap, double vn, double vp,
                           double *lo, double *hi)
{
    *hi = INFINITY;
    *lo = -INFINITY;
    if (vp < INFINITY) {
        *hi = velocity_landing(V, A, vp, jn, jp, an, ap, vn, vp);
        if (*hi != *hi)
            *hi = ceiling(V, A, jn, an, vp) - A;
    }
    if (vn > -INFINITY) {
        *lo = velocity_landing(V, A, vn, jn, jp, an, ap, vn, vp);
        if (*lo != *lo)
            *lo = -ceiling(-V, -A, -jp, -ap, -vn) - A;
    }
}

static int meet(double *lo, double *hi, double l2, double h2)
{
    double tol = 1e-9 * (fabs(*lo) + fabs(*hi)), nl, nh;
    if (l2 > h2) {
        double m = 0.5 * (l2 + h2);
        m = m < *lo ? *lo : (m > *hi ? *hi : m);
        *lo = m;
        *hi = m;
        return l2 - h2 > tol;
    }
    nl = l2 > *lo ? l2 : *lo;
    nh = h2 < *hi ? h2 : *hi;
    if (nl <= nh) {
        *lo = nl;
        *hi = nh;
        return 0;
    }
    if (l2 > *hi) {
        int bad = l2 - *hi > tol;
        *lo = *hi;
        return bad;
    } else {
        int bad = *lo - h2 > tol;
        *hi = *lo;
        return bad;
    }
}

/* ------------------------------------------------------------ the law */

static double landing(double E, double V, double A, double vx, double ax, double jn, double jp, double an,
                      double ap, double vn, double vp)
{
    double j[3];
    int i;
    landing_jerks(E, V, A, &j[0], &j[1], &j[2]);
    if (!(jn <= j[0] && j[0] <= jp && jn <= j[1] && j[1] <= jp && jn <= j[2] && j[2] <= jp))
        return NAN;
    for (i = 0; i < 3; i++) {
        vx = vx + ax + 0.5 * j[i];
        ax = ax + j[i];
        if (!(an <= ax && ax <= ap && vn <= vx && vx <= vp))
            return NAN;
    }
    return j[0];
}

static int between(double a, double x, double b) { return (a < x && x < b) || (b < x && x < a); }

static double edge(double E, double V, double A, double jn, double jp, double ean, double eap, double lo,
                   double hi, double d, double guess)
{
    double far = d > 0.0 ? hi : lo, near = d > 0.0 ? lo : hi, good, bad, tol;
    int i;
    if (!(d * rest_after(E, V, A, far, jn, jp, ean, eap) > 0.0))
        return far;
    if (d * rest_after(E, V, A, near, jn, jp, ean, eap) > 0.0)
        return near;
    good = near;
    bad = far;
    tol = (hi - lo) * 2.2737367544323206e-13;
    if (between(good, guess, bad)) {
        if (d * rest_after(E, V, A, guess, jn, jp, ean, eap) > 0.0) {
            bad = guess;
        } else {
            double nudge;
            good = guess;
            nudge = guess + d * tol;
            if (between(good, nudge, bad) && d * rest_after(E, V, A, nudge, jn, jp, ean, eap) > 0.0)
                return guess;
        }
    }
    for (i = 0; i < 100; i++) {
        double mid = 0.5 * (good + bad);
        if (mid == good || mid == bad)
            break;
        if (d * rest_after(E, V, A, mid, jn, jp, ean, eap) > 0.0)
            bad = mid;
        else
            good = mid;
    }
    return good;
}

static double jerk_law(double E, double V, double A, double vx, double ax, double jn, double jp, double an,
                       double ap, double ean, double eap, double ean0, double eap0, double vn, double vp, double rv,
                       double ra, int *conflict)
{
    double j = landing(E, V, A, vx, ax, jn, jp, an, ap, vn, vp), lo = jn, hi = jp, vl, vh, rest, guess, d;
    int bad_a, bad_v;
    Stop st;
    *conflict = 0;
    if (j == j)
        return j;
    stop_of(E, V, A, jn, jp, ean, eap, &st);
    j = long_landing(&st, vn, vp, rv, ra, st.sign > 0.0 ? ean0 : -eap0);
    if (j == j)
        return j < jn ? jn : (j > jp ? jp : j);
    bad_a = meet(&lo, &hi, an - ax, ap - ax);
    velocity_range(vx, ax, jn, jp, an, ap, vn, vp, &vl, &vh);
    bad_v = meet(&lo, &hi, vl, vh);
    oriented_rest(&st, E, V, A, jn, jp, ean, eap, &rest, &guess);
    d = rest < 0.0 ? 1.0 : -1.0;
    *conflict = bad_a || bad_v;
    return edge(E, V, A, jn, jp, ean, eap, lo, hi, d, guess);
}

/* ------------------------------------------------------------ conditioning */

static double jerk_bound(double j)
{
    if (-U_TINY < j && j < U_TINY)
        return j * 0.0;
    if (JERK_LIMIT < j && j < INFINITY)
        return JERK_LIMIT;
    if (-INFINITY < j && j < -JERK_LIMIT)
        return -JERK_LIMIT;
    return j;
}

static void jerk_range(double j_min, double j_max, double u_min, double u_max, double T, double *lo, double *hi)
{
    double big = JERK_CAP, sweep;
    j_min = jerk_bound(j_min);
    j_max = jerk_bound(j_max);
    if (-INFINITY < j_min && j_min < INFINITY && fabs(j_min) > big)
        big = fabs(j_min);
    if (-INFINITY < j_max && j_max < INFINITY && fabs(j_max) > big)
        big = fabs(j_max);
    sweep = (fabs(u_min) + fabs(u_max)) / T;
    if (sweep > big)
        big = sweep > JERK_LIMIT ? JERK_LIMIT : sweep;
    if (j_min == INFINITY)
        j_min = big;
    else if (j_min == -INFINITY)
        j_min = -big;
    if (j_max == INFINITY)
        j_max = big;
    else if (j_max == -INFINITY)
        j_max = -big;
    *lo = j_min;
    *hi = j_max;
}

typedef struct {
    double r, rdot, rddot;
    int have;
} RefHold3;

static void reference_hold(RefHold3 *h, double *r, double *rdot, double *rddot, double x, double T)
{
    if (-INFINITY < *r && *r < INFINITY && -INFINITY < *rdot && *rdot < INFINITY && -INFINITY < *rddot &&
        *rddot < INFINITY) {
        h->have = 1;
    } else if (h->have) {
        *r = h->r + T * h->rdot + 0.5 * T * T * h->rddot;
        *rdot = h->rdot + T * h->rddot;
        *rddot = h->rddot;
    } else {
        *r = x;
        *rdot = 0.0;
        *rddot = 0.0;
    }
    *rdot = *rdot > V_LIMIT ? V_LIMIT : (*rdot < -V_LIMIT ? -V_LIMIT : *rdot);
    *rddot = *rddot > ACCEL_LIMIT ? ACCEL_LIMIT : (*rddot < -ACCEL_LIMIT ? -ACCEL_LIMIT : *rddot);
    h->r = *r;
    h->rdot = *rdot;
    h->rddot = *rddot;
}

/* BoundConditioner3: held l[0..5] = (u_min, u_max, v_min, v_max, j_min, j_max); returns empty */
static int condition_bounds(double *l, const double *b, double T, double *c)
{
    int empty = 0;
    if (b[0] == b[0]) l[0] = b[0];
    if (b[1] == b[1]) l[1] = b[1];
    if (b[2] < V_LIMIT) l[2] = b[2] <= -V_LIMIT ? -INFINITY : b[2];
    if (b[3] > -V_LIMIT) l[3] = b[3] >= V_LIMIT ? INFINITY : b[3];
    if (b[4] == b[4]) l[4] = b[4];
    if (b[5] == b[5]) l[5] = b[5];
    accel_range(l[0], l[1], &c[0], &c[1]);
    if (c[1] < c[0]) {
        c[0] = c[1] = 0.5 * (c[0] + c[1]);
        empty = 1;
    }
    jerk_range(l[4], l[5], c[0], c[1], T, &c[4], &c[5]);
    if (c[5] < c[4]) {
        c[4] = c[5] = 0.5 * (c[4] + c[5]);
        empty = 1;
    }
    c[2] = l[2];
    c[3] = l[3] < l[2] ? l[2] : l[3];
    return empty;
}

/* ------------------------------------------------------------ the core type */

typedef struct {
    PyObject_HEAD
    double T, h2, h3, T2, T3;
    double x, xdot, xddot, x_lo, xdot_lo, xddot_lo;
    RefHold3 ref;
    double held[6];
    PyTypeObject *sample_type;
} Core3;

static void core_reset_state(Core3 *self, double x0, double xdot0, double xddot0)
{
    self->x = x0;
    self->xdot = xdot0;
    self->xddot = xddot0;
    self->x_lo = 0.0;
    self->xdot_lo = 0.0;
    self->xddot_lo = 0.0;
    self->ref.r = 0.0;
    self->ref.rdot = 0.0;
    self->ref.rddot = 0.0;
    self->ref.have = 0;
    self->held[0] = -INFINITY;
    self->held[1] = INFINITY;
    self->held[2] = -INFINITY;
    self->held[3] = INFINITY;
    self->held[4] = 0.0;
    self->held[5] = 0.0;
}

static PyObject *sample3_type(void)
{
    PyObject *mod = PyImport_ImportModule("atls.core.filter3"), *t;
    if (mod == NULL)
        return NULL;
    t = PyObject_GetAttrString(mod, "Sample3");
    Py_DECREF(mod);
    if (t != NULL && !(PyType_Check(t) && PyType_IsSubtype((PyTypeObject *)t, &PyTuple_Type))) {
        Py_DECREF(t);
        PyErr_SetString(PyExc_TypeError, "atls.core.filter3.Sample3 must be a tuple subclass");
        return NULL;
    }
    return t;
}

static int Core3_init(Core3 *self, PyObject *args, PyObject *kwds)
{
    double T, x0, xdot0, xddot0;
    PyObject *t;
    if (!PyArg_ParseTuple(args, "dddd", &T, &x0, &xdot0, &xddot0))
        return -1;
    t = sample3_type();
    if (t == NULL)
        return -1;
    Py_XSETREF(self->sample_type, (PyTypeObject *)t);
    self->T = T;
    self->h2 = 0.5 * T * T;
    self->h3 = T * T * T / 6.0;
    self->T2 = T * T;
    self->T3 = self->T2 * T;
    core_reset_state(self, x0, xdot0, xddot0);
    return 0;
}

static void Core3_dealloc(Core3 *self)
{
    Py_XDECREF(self->sample_type);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Core3_reset(Core3 *self, PyObject *args)
{
    double x0, xdot0, xddot0;
    if (!PyArg_ParseTuple(args, "ddd", &x0, &xdot0, &xddot0))
        return NULL;
    core_reset_state(self, x0, xdot0, xddot0);
    Py_RETURN_NONE;
}

/* what atls.core.filter3._arg accepts: floats and anything with __float__ or __index__ */
static int as_double(PyObject *o, double *out)
{
    *out = PyFloat_AsDouble(o);
    return !(*out == -1.0 && PyErr_Occurred());
}

static int bounds_args(PyObject *bounds, double *b)
{
    PyObject *t = PyTuple_Check(bounds) ? Py_NewRef(bounds) : PySequence_Tuple(bounds);
    int ok = 1, i;
    if (t == NULL)
        return 0;
    if (PyTuple_GET_SIZE(t) != 6) {
        Py_DECREF(t);
        PyErr_SetString(PyExc_TypeError, "bounds must hold 6 values (u_min, u_max, v_min, v_max, j_min, j_max)");
        return 0;
    }
    for (i = 0; i < 6 && ok; i++)
        ok = as_double(PyTuple_GET_ITEM(t, i), &b[i]);
    Py_DECREF(t);
    return ok;
}

/* atls.core.filter3.PyCore3.step */
static PyObject *Core3_step(Core3 *self, PyObject *const *args, Py_ssize_t nargs)
{
    double T = self->T, x, v, a, xl, vl, al, r, rdot, rddot, b[6], c[6], e, ean0, eap0, ean, eap, jn, jp, J, hi,
           lo;
    int empty, conflict;
    PyObject *sample;

    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "step(r, rdot, rddot, bounds) takes 4 arguments");
        return NULL;
    }
    if (!as_double(args[0], &r) || !as_double(args[1], &rdot) || !as_double(args[2], &rddot) ||
        !bounds_args(args[3], b))
        return NULL;
    x = self->x;
    v = self->xdot;
    a = self->xddot;
    reference_hold(&self->ref, &r, &rdot, &rddot, x, T);
    empty = condition_bounds(self->held, b, T, c);
    rdot = rdot > c[3] ? c[3] : (rdot < c[2] ? c[2] : rdot);
    rddot = rddot > c[1] ? c[1] : (rddot < c[0] ? c[0] : rddot);
    xl = self->x_lo;
    vl = self->xdot_lo;
    al = self->xddot_lo;
    e = (x - r) + xl;
    e = e > FAR ? FAR : (e < -FAR ? -FAR : e);
    ean0 = c[0] - rddot;
    eap0 = c[1] - rddot;
    widen_to_zero(ean0, eap0, &ean, &eap);
    widen_to_zero(c[4], c[5], &jn, &jp);
    J = jerk_law(e / self->T3, ((v - rdot) + vl) / self->T2, ((a - rddot) + al) / T, v / self->T2, a / T, jn, jp,
                 c[0] / T, c[1] / T, ean / T, eap / T, ean0 / T, eap0 / T, c[2] / self->T2, c[3] / self->T2,
                 rdot / self->T2, rddot / T, &conflict);
    J = J < c[4] ? c[4] : (J > c[5] ? c[5] : J);
    /* PyCore3.step: the update in double-word arithmetic */
    two_sum(x, T * v + self->h2 * a + self->h3 * J, &hi, &lo);
    two_sum(hi, xl + (lo + (T * vl + self->h2 * al)), &self->x, &self->x_lo);
    two_sum(v, T * a + self->h2 * J, &hi, &lo);
    two_sum(hi, vl + (lo + T * al), &self->xdot, &self->xdot_lo);
    two_sum(a, T * J, &hi, &lo);
    two_sum(hi, al + lo, &self->xddot, &self->xddot_lo);

    sample = self->sample_type->tp_alloc(self->sample_type, 5);
    if (sample == NULL)
        return NULL;
    PyTuple_SET_ITEM(sample, 0, PyFloat_FromDouble(x));
    PyTuple_SET_ITEM(sample, 1, PyFloat_FromDouble(v));
    PyTuple_SET_ITEM(sample, 2, PyFloat_FromDouble(a));
    PyTuple_SET_ITEM(sample, 3, PyFloat_FromDouble(J));
    PyTuple_SET_ITEM(sample, 4, Py_NewRef((empty || conflict) ? Py_True : Py_False));
    return sample;
}

static PyObject *Core3_get_x(Core3 *self, void *closure) { return PyFloat_FromDouble(self->x); }
static PyObject *Core3_get_xdot(Core3 *self, void *closure) { return PyFloat_FromDouble(self->xdot); }
static PyObject *Core3_get_xddot(Core3 *self, void *closure) { return PyFloat_FromDouble(self->xddot); }
static PyObject *Core3_get_T(Core3 *self, void *closure) { return PyFloat_FromDouble(self->T); }

static PyGetSetDef Core3_getset[] = {
    {"x", (getter)Core3_get_x, NULL, "x_k", NULL},
    {"xdot", (getter)Core3_get_xdot, NULL, "xdot_k", NULL},
    {"xddot", (getter)Core3_get_xddot, NULL, "xddot_k", NULL},
    {"T", (getter)Core3_get_T, NULL, "sampling time", NULL},
    {NULL},
};

static PyMethodDef Core3_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Core3_step, METH_FASTCALL, "step(r, rdot, rddot, bounds) -> Sample3"},
    {"reset", (PyCFunction)Core3_reset, METH_VARARGS, "reset(x0, xdot0, xddot0)"},
    {NULL},
};

static PyTypeObject Core3Type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "atls.core._cfilter3.Core3",
    .tp_basicsize = sizeof(Core3),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The third-order filter's state and step, Core3(T, x0, xdot0, xddot0): atls.core.filter3.PyCore3 in C",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Core3_init,
    .tp_dealloc = (destructor)Core3_dealloc,
    .tp_methods = Core3_methods,
    .tp_getset = Core3_getset,
};

static PyObject *py_discrete_rest(PyObject *mod, PyObject *args)
{
    double E, V, A, jn, jp, an, ap, r, f;
    if (!PyArg_ParseTuple(args, "ddddddd", &E, &V, &A, &jn, &jp, &an, &ap))
        return NULL;
    discrete_rest(E, V, A, jn, jp, an, ap, &r, &f);
    return Py_BuildValue("(dd)", r, f);
}

static PyObject *py_jerk_law(PyObject *mod, PyObject *args)
{
    double q[17], J;
    int conflict;
    if (!PyArg_ParseTuple(args, "ddddddddddddddddd", &q[0], &q[1], &q[2], &q[3], &q[4], &q[5], &q[6], &q[7],
                          &q[8], &q[9], &q[10], &q[11], &q[12], &q[13], &q[14], &q[15], &q[16]))
        return NULL;
    J = jerk_law(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8], q[9], q[10], q[11], q[12], q[13], q[14],
                 q[15], q[16], &conflict);
    return Py_BuildValue("(dO)", J, conflict ? Py_True : Py_False);
}

static PyMethodDef module_methods[] = {
    {"discrete_rest", py_discrete_rest, METH_VARARGS, "discrete_rest(E, V, A, jn, jp, an, ap) -> (rest, first jerk)"},
    {"jerk_law", py_jerk_law, METH_VARARGS,
     "jerk_law(E, V, A, vx, ax, jn, jp, an, ap, ean, eap, ean0, eap0, vn, vp, rv, ra) -> (jerk, conflict)"},
    {NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_cfilter3", "The third-order filter's core in C (see atls.core.filter3).", -1,
    module_methods,
};

PyMODINIT_FUNC PyInit__cfilter3(void)
{
    PyObject *m, *constants;
    if (PyType_Ready(&Core3Type) < 0)
        return NULL;
    m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddObjectRef(m, "Core3", (PyObject *)&Core3Type) < 0 ||
        PyModule_AddIntConstant(m, "CORE_VERSION3", CORE_VERSION3) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    /* the constants as compiled, which atls.core.filter3 compares with its own on first use */
    constants = Py_BuildValue("{s:d,s:d,s:d,s:d,s:d,s:d,s:d,s:d,s:d}", "ACCEL_CAP", ACCEL_CAP, "ACCEL_LIMIT",
                              ACCEL_LIMIT, "U_TINY", U_TINY, "ZERO_MARGIN", ZERO_MARGIN, "V_LIMIT", V_LIMIT, "FAR",
                              FAR, "JERK_CAP", JERK_CAP, "JERK_LIMIT", JERK_LIMIT, "STOP_HORIZON", STOP_HORIZON);
    if (constants == NULL || PyModule_AddObject(m, "CONSTANTS", constants) < 0) {
        Py_XDECREF(constants);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
