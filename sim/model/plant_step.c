/* Hand-written numerics around the generated equations of motion (sim/_generated/eom.c):
 * state derivative (Cholesky solve of M qdd = rhs), a fixed-step RK4 macro step with internal
 * sub-steps, the passive retractor (lock, load limiter, pretensioner) and the chest sensor output.
 * State x = [q(14), qd(14)]; units SI; conventions in README.md. */
#include <math.h>
#include <string.h>

#define NQ 14
#define NX 28

void ab_mass(const double *q, const double *p, double *out);
void ab_rhs(const double *q, const double *qd, double f_belt, double a_veh, const double *p, double *out);
void ab_belt(const double *q, const double *p, double *out);
void ab_sensor(const double *q, const double *qd, const double *p, double *out);

/* Restraint modes */
#define AB_FORCE 0   /* belt force given (actuator), held over the macro step */
#define AB_LOCKED 1  /* locked retractor: spring to x_lock, load limiter, optional pretensioner */

/* rp: k_lock, c_lock, load_limit, pt_fire_s, pt_end_s, pt_rate_mps, pt_force_n, f_rewind_n.
 * The rewind spring keeps at least f_rewind on the webbing: slack is wound in, and the lock
 * follows it (see ab_step), so a slack belt never leaves the spool drifting. */
static double locked_force(const double *x, const double *rp, double x_lock)
{
    double f = rp[0] * (x[13] - x_lock) + rp[1] * x[NQ + 13];
    if (f < rp[7]) f = rp[7];
    if (f > rp[2]) f = rp[2];
    return f;
}

/* Solve M y = b in place for SPD M (row-major, full); returns 0, or -1 if not positive definite. */
static int chol_solve(double *M, double *b)
{
    for (int j = 0; j < NQ; ++j) {
        double d = M[j * NQ + j];
        for (int k = 0; k < j; ++k) d -= M[j * NQ + k] * M[j * NQ + k];
        if (!(d > 0.0)) return -1;
        d = sqrt(d);
        M[j * NQ + j] = d;
        for (int i = j + 1; i < NQ; ++i) {
            double s = M[i * NQ + j];
            for (int k = 0; k < j; ++k) s -= M[i * NQ + k] * M[j * NQ + k];
            M[i * NQ + j] = s / d;
        }
    }
    for (int i = 0; i < NQ; ++i) {
        double s = b[i];
        for (int k = 0; k < i; ++k) s -= M[i * NQ + k] * b[k];
        b[i] = s / M[i * NQ + i];
    }
    for (int i = NQ - 1; i >= 0; --i) {
        double s = b[i];
        for (int k = i + 1; k < NQ; ++k) s -= M[k * NQ + i] * b[k];
        b[i] = s / M[i * NQ + i];
    }
    return 0;
}

static void full_mass(const double *q, const double *p, double *M)
{
    double tri[NQ * (NQ + 1) / 2];
    ab_mass(q, p, tri);
    int n = 0;
    for (int i = 0; i < NQ; ++i)
        for (int j = i; j < NQ; ++j) {
            M[i * NQ + j] = tri[n];
            M[j * NQ + i] = tri[n];
            ++n;
        }
}

/* xdot = f(x, f_belt, a_veh). Returns 0, or -1 when the mass matrix is not positive definite. */
int ab_xdot(const double *x, double f_belt, double a_veh, const double *p, double *xdot)
{
    double M[NQ * NQ];
    full_mass(x, p, M);
    ab_rhs(x, x + NQ, f_belt, a_veh, p, xdot + NQ);
    memcpy(xdot, x + NQ, NQ * sizeof(double));
    return chol_solve(M, xdot + NQ);
}

/* Chest accelerometer x reading: absolute acceleration of the sensor point (relative acceleration
 * plus the vehicle's) projected on the thorax axis; gravity excluded (offset-zeroed channel). */
double ab_chest_accel(const double *x, const double *xdot, double a_veh, const double *p)
{
    double s[32];
    ab_sensor(x, x + NQ, p, s);
    double ax = s[28] + a_veh, az = s[29];
    for (int j = 0; j < NQ; ++j) {
        ax += s[j] * xdot[NQ + j];
        az += s[NQ + j] * xdot[NQ + j];
    }
    return ax * s[30] + az * s[31];
}

/* Linear model option: lin = [x_eq(NX), u_eq(2), A(NX*NX), B(NX*2), Ca(NX), Da(2), a_eq] */
#define LIN_SIZE (NX + 2 + NX * NX + NX * 2 + NX + 2 + 1)
static void lin_xdot(const double *x, double f, double a, const double *lin, double *xdot)
{
    const double *xe = lin, *ue = lin + NX, *A = lin + NX + 2, *B = A + NX * NX;
    double dx[NX];
    for (int i = 0; i < NX; ++i) dx[i] = x[i] - xe[i];
    double du0 = f - ue[0], du1 = a - ue[1];
    for (int i = 0; i < NX; ++i) {
        double s = B[2 * i] * du0 + B[2 * i + 1] * du1;
        for (int j = 0; j < NX; ++j) s += A[i * NX + j] * dx[j];
        xdot[i] = s;
    }
}

static double lin_chest(const double *x, double f, double a, const double *lin)
{
    const double *xe = lin, *ue = lin + NX, *Ca = lin + NX + 2 + NX * NX + NX * 2, *Da = Ca + NX;
    double s = Ca[NX + 2] + Da[0] * (f - ue[0]) + Da[1] * (a - ue[1]);
    for (int j = 0; j < NX; ++j) s += Ca[j] * (x[j] - xe[j]);
    return s;
}

static int any_xdot(const double *x, double f, double a, const double *p, const double *lin, double *xdot)
{
    if (lin) {
        lin_xdot(x, f, a, lin, xdot);
        return 0;
    }
    return ab_xdot(x, f, a, p, xdot);
}

static double belt_force(const double *x, int mode, double f_in, const double *rp, double x_lock)
{
    return mode == AB_LOCKED ? locked_force(x, rp, x_lock) : f_in;
}

/* One macro step of length h with nsub RK4 sub-steps. The vehicle acceleration is interpolated
 * linearly from a0 (at t) to a1 (at t+h); in AB_FORCE mode the belt force f_in is held.
 * rs[0] is the retractor lock position (AB_LOCKED), updated between sub-steps: the load limiter
 * ratchets it out, the pretensioner pulls it in until its stall force. Returns 0 or -1. */
int ab_step(double *x, double t, double h, int nsub, int mode, double f_in, double a0, double a1,
            const double *p, const double *lin, const double *rp, double *rs, double *f_out)
{
    double k1[NX], k2[NX], k3[NX], k4[NX], xt[NX];
    double dt = h / nsub;
    int rc = 0;
    for (int s = 0; s < nsub; ++s) {
        double ts = t + s * dt;
        double aa = a0 + (a1 - a0) * (s * dt) / h;
        double am = a0 + (a1 - a0) * ((s + 0.5) * dt) / h;
        double ab = a0 + (a1 - a0) * ((s + 1.0) * dt) / h;
        double xl = rs[0];
        rc |= any_xdot(x, belt_force(x, mode, f_in, rp, xl), aa, p, lin, k1);
        for (int i = 0; i < NX; ++i) xt[i] = x[i] + 0.5 * dt * k1[i];
        rc |= any_xdot(xt, belt_force(xt, mode, f_in, rp, xl), am, p, lin, k2);
        for (int i = 0; i < NX; ++i) xt[i] = x[i] + 0.5 * dt * k2[i];
        rc |= any_xdot(xt, belt_force(xt, mode, f_in, rp, xl), am, p, lin, k3);
        for (int i = 0; i < NX; ++i) xt[i] = x[i] + dt * k3[i];
        rc |= any_xdot(xt, belt_force(xt, mode, f_in, rp, xl), ab, p, lin, k4);
        for (int i = 0; i < NX; ++i) x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        if (mode == AB_LOCKED) {
            double te = ts + dt;
            if (te > rp[3] && ts < rp[4]) {
                double x_stall = x[13] - rp[6] / rp[0];
                double nl = rs[0] - rp[5] * dt;
                if (nl < x_stall) nl = (x_stall < rs[0]) ? x_stall : rs[0];
                rs[0] = nl;
            }
            double x_ll = x[13] - rp[2] / rp[0];
            if (rs[0] < x_ll) rs[0] = x_ll;   /* load limiter: webbing paid out for good */
            double x_rw = x[13] - rp[7] / rp[0];
            if (rs[0] > x_rw) rs[0] = x_rw;   /* rewound slack: the lock takes the new position */
        }
    }
    *f_out = belt_force(x, mode, f_in, rp, rs[0]);
    return rc;
}

/* Many macro steps in one call (batch simulation): a[k] is the vehicle acceleration at t0 + k h,
 * f[k] the belt force held over step k (AB_FORCE). Writes states xs[(k+1)*NX] and the chest
 * acceleration and belt force at the end of every step; lin (or NULL) selects the linear model.
 * Returns 0 or -1 (stops at the failure). */
int ab_run(double *x, double t0, double h, int nsub, int nsteps, int mode, const double *f,
           const double *a, const double *p, const double *lin, const double *rp, double *rs,
           double *xs, double *a_chest, double *f_belt)
{
    double xd[NX];
    for (int k = 0; k < nsteps; ++k) {
        double fo;
        if (ab_step(x, t0 + k * h, h, nsub, mode, f ? f[k] : 0.0, a[k], a[k + 1], p, lin, rp, rs, &fo)) return -1;
        memcpy(xs + (size_t)k * NX, x, NX * sizeof(double));
        if (lin) {
            a_chest[k] = lin_chest(x, fo, a[k + 1], lin);
        } else {
            if (ab_xdot(x, fo, a[k + 1], p, xd)) return -1;
            a_chest[k] = ab_chest_accel(x, xd, a[k + 1], p);
        }
        f_belt[k] = fo;
    }
    return 0;
}
