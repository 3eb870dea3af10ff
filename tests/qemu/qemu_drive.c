/* qemu_drive.c: a drive image's statuses against the reference (qemu_drive.h). The bounds are
 * those of tests/unit/test_drive_reference.c, which judges the host build of the drive the same
 * way: q q_abs; qd, qdd kin_rel of their peak; tau tau_rel of its peak; power the bound the two
 * imply; theta_cmd and omega_cmd 2 pi / lead times the q and qd bounds plus float's rounding of
 * theta (|theta| < 256 rad: 2^-16) and the wire's LSB. Here the reference is evaluated at the
 * very setpoints sent (the wire's integers), so the bounds hold the drive's own error only. */
#include "qemu_drive.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pm3r_drive_frames.h"
#include "pm3r_ref.h"
#include "vectors.h"

/* The wire's fraction bits (firmware/src/app/pm3r_wire.h; the DBC's scales). */
static const int kSetpointFb[4] = {31, 27, 23, 17};
enum { FB_Q = 31, FB_QD = 28, FB_QDD = 24, FB_TAU = 27, FB_POWER = 20, FB_THETA = 20, FB_OMEGA = 17 };

typedef struct status_line {
    int seen;
    long v[9]; /* q qd qdd tau power theta_cmd omega_cmd tau_cmd saturated */
} status_line;

int qemu_drive_check(const char *top, const char *label, const char *variant, const char *output)
{
    const pm3r_vec_tol *tol = strcmp(variant, "q31") == 0 ? &pm3r_vec_tol_q31 : &pm3r_vec_tol_f32;
    pm3r_ref_params params;
    if (pm3r_vec_load_params(top, PM3R_VEC_DEFAULT_PARAMS, &params) != 0) {
        return 1;
    }
    static status_line got[PM3R_DRIVE_FRAMES];
    memset(got, 0, sizeof got);
    int failures = 0;
    unsigned lines = 0, expected_seq = 0;
    for (const char *p = strstr(output, "status "); p != NULL; p = strstr(p + 1, "\nstatus ")) {
        if (p != output && p[-1] != '\n' && p[0] != '\n') {
            continue;
        }
        const char *s = p[0] == '\n' ? p + 8 : p + 7;
        char *end = NULL;
        const unsigned long seq = strtoul(s, &end, 10);
        status_line line = {1, {0}};
        for (int k = 0; k < 9; ++k) {
            line.v[k] = strtol(end, &end, 10);
        }
        if (seq >= PM3R_DRIVE_FRAMES || seq != expected_seq) {
            printf("    %s: status %lu out of order (want %u)\n", label, seq, expected_seq);
            ++failures;
            continue;
        }
        got[seq] = line;
        ++expected_seq;
        ++lines;
    }
    if (lines != PM3R_DRIVE_FRAMES) {
        printf("    %s: %u statuses, want %u\n", label, lines, PM3R_DRIVE_FRAMES);
        ++failures;
    }

    static pm3r_ref_output ref[PM3R_DRIVE_FRAMES];
    double peak_qd = 0, peak_qdd = 0, peak_tau = 0, peak_dtheta = 0;
    for (unsigned k = 0; k < PM3R_DRIVE_FRAMES; ++k) {
        pm3r_ref_input in;
        memset(&in, 0, sizeof in);
        double *dst[4] = {in.phi, in.dphi, in.ddphi, in.dddphi};
        for (int q = 0; q < 4; ++q) {
            for (int i = 0; i < 3; ++i) {
                dst[q][i] = ldexp((double)pm3r_drive_frames[k][q][i], -kSetpointFb[q]);
            }
        }
        pm3r_vec_margin margin;
        if (pm3r_vec_expected(&params, &in, &ref[k], &margin) != 0) {
            printf("    %s: the reference refuses setpoint %u\n", label, k);
            return failures + 1;
        }
        for (int i = 0; i < 3; ++i) {
            peak_qd = fmax(peak_qd, fabs(ref[k].qd[i]));
            peak_qdd = fmax(peak_qdd, fabs(ref[k].qdd[i]));
            peak_tau = fmax(peak_tau, fabs(ref[k].tau[i]));
            peak_dtheta = fmax(peak_dtheta, fabs(ref[k].dtheta[i]));
        }
    }
    const int i = 0; /* node 1 */
    const double rev = 2.0 * 3.14159265358979323846 / params.chain[i].lead;
    const double bound[7] = {tol->q_abs,
                             tol->kin_rel * peak_qd,
                             tol->kin_rel * peak_qdd,
                             tol->tau_rel * peak_tau,
                             (tol->tau_rel + tol->kin_rel) * peak_tau * peak_dtheta,
                             rev * tol->q_abs + ldexp(1.0, -16) + ldexp(1.0, -FB_THETA),
                             rev * tol->kin_rel * peak_qd + ldexp(1.0, -FB_OMEGA)};
    static const char *const names[7] = {"q", "qd", "qdd", "tau", "power", "theta_cmd", "omega_cmd"};
    static const int fbs[7] = {FB_Q, FB_QD, FB_QDD, FB_TAU, FB_POWER, FB_THETA, FB_OMEGA};
    double worst[7] = {0, 0, 0, 0, 0, 0, 0};
    for (unsigned k = 0; k < PM3R_DRIVE_FRAMES; ++k) {
        if (!got[k].seen) {
            continue;
        }
        const pm3r_ref_output *r = &ref[k];
        const double want[7] = {r->q[i], r->qd[i], r->qdd[i], r->tau[i], r->power[i], rev * r->q[i],
                                rev * r->qd[i]};
        for (int n = 0; n < 7; ++n) {
            const double err = fabs(ldexp((double)got[k].v[n], -fbs[n]) - want[n]);
            worst[n] = fmax(worst[n], err / bound[n]);
            if (!(err <= bound[n])) {
                if (failures < 10) {
                    printf("    %s: setpoint %u: %s error %.3g > bound %.3g\n", label, k, names[n], err, bound[n]);
                }
                ++failures;
            }
        }
        if (got[k].v[7] != got[k].v[3]) { /* FEEDFORWARD mode: the core's torque */
            printf("    %s: setpoint %u: tau_cmd %ld != tau %ld\n", label, k, got[k].v[7], got[k].v[3]);
            ++failures;
        }
        if (got[k].v[8] != 0) {
            printf("    %s: setpoint %u: saturated\n", label, k);
            ++failures;
        }
    }
    printf("    %s (%s tolerances, %u statuses) worst error / bound:", label, tol->variant, lines);
    for (int n = 0; n < 7; ++n) {
        printf(" %s %.3f", names[n], worst[n]);
    }
    printf("\n");
    return failures;
}
