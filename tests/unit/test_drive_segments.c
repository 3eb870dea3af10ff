/* test_drive_segments.c: when the drive sets up its interpolation segments. A segment is set
 * up when the setpoint that completes it is received (so that the control cycle reaching it
 * does not pay for it), or by that cycle when the setpoint came in a burst with others and no
 * later reception prepared it. Invariants checked in real time, both core variants, on the
 * coning trajectory (default machine, cycle 100 us, setpoints 1 ms apart):
 *   - setpoints streamed 3 ms ahead, one per period: before every cycle that passes a knot,
 *     the segment after it is already set up (its slot is valid) whenever its knot is in;
 *   - the outputs (every cycle's servo commands, every status) are the same, bit for bit, when
 *     the same setpoints arrive all at once before the first cycle: the time of the set-up
 *     changes nothing but the time. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "test_main.h"

/* As many as the drive queues (PM3R_DRIVE_KNOTS), so that a burst of all of them is taken. */
#define N_SETPOINTS PM3R_DRIVE_KNOTS
#define LEAD_US 3000u
/* Ten 100 us cycles per 1 ms setpoint period, and a few to spare. */
#define MAX_CYCLES (10u * N_SETPOINTS + 16u)

typedef struct {
    int32_t theta[MAX_CYCLES], omega[MAX_CYCLES], tau[MAX_CYCLES];
    size_t cycles;
    struct pm3r_can_status_1_t status[N_SETPOINTS];
    size_t statuses;
} run_out;

static pm3r_drive drive;
static fake_port port;

static void inject(uint16_t k)
{
    double v[4][3];
    fake_coning((double)k * 1e-3, v);
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, k, 1000u * k, v[0], v[1], v[2], v[3]), 0);
    fake_send_frame(&drive, &port, &f);
}

/* Bit s of seg_valid for the segment from knot j to knot j + 1 (0: the current one). */
static int segment_valid(unsigned j)
{
    return ((unsigned)drive.seg_valid >> (drive.seg_cur ^ j) & 1u) != 0u;
}

static void run(pm3r_drive_variant variant, int burst, run_out *out)
{
    memset(out, 0, sizeof *out);
    assert_int_equal(fake_drive_init(&drive, &port, 1u, variant, PM3R_DRIVE_REALTIME), 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    fake_port_clear_tx(&port);
    uint16_t next = 0u;
    if (burst) {
        while (next < N_SETPOINTS) {
            inject(next++);
        }
    }
    const uint32_t last_t = 1000u * (N_SETPOINTS - 1u);
    if (!burst) {
        inject(next++);
    }
    while (drive.next_cycle_us <= last_t) {
        const uint32_t t = drive.next_cycle_us;
        int received = 0;
        while (next < N_SETPOINTS && 1000u * next <= t + LEAD_US) {
            inject(next++);
            received = 1;
        }
        /* Streamed: each knot's reception prepared the segments it completes, so a cycle
         * that passes knot 1 finds the segment after it ready (its end knot is in, as the
         * lead keeps three ahead) when a setpoint came since the last knot was passed. The
         * stream's tail, after the last setpoint, has no reception to do it. */
        const pm3r_drive_knot *k1 = &drive.knot[(drive.knot_first + 1u) % PM3R_DRIVE_KNOTS];
        if (!burst && received && drive.knot_count >= 3u && k1->t_us <= t) {
            assert_true(segment_valid(1u));
        }
        if (!burst && drive.knot_count >= 2u) {
            assert_true(segment_valid(0u));
        }
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
        assert_true(out->cycles < MAX_CYCLES);
        out->theta[out->cycles] = drive.servo.theta_raw;
        out->omega[out->cycles] = drive.servo.omega_raw;
        out->tau[out->cycles] = drive.servo.tau_raw;
        ++out->cycles;
    }
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    assert_int_equal(drive.cnt.underrun, 0u);
    const size_t n = fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID);
    assert_int_equal(n, N_SETPOINTS);
    for (size_t i = 0; i < n; ++i) {
        const pm3r_can_frame *f = fake_port_find_id(&port, PM3R_CAN_STATUS_1_FRAME_ID, i);
        assert_non_null(f);
        assert_int_equal(pm3r_can_status_1_unpack(&out->status[i], f->data, f->len), 0);
    }
    out->statuses = n;
}

static void same_outputs(pm3r_drive_variant variant)
{
    static run_out streamed, burst;
    run(variant, 0, &streamed);
    run(variant, 1, &burst);
    assert_int_equal(streamed.cycles, burst.cycles);
    assert_true(streamed.cycles >= 10u * (N_SETPOINTS - 1u));
    for (size_t c = 0; c < streamed.cycles; ++c) {
        assert_int_equal(streamed.theta[c], burst.theta[c]);
        assert_int_equal(streamed.omega[c], burst.omega[c]);
        assert_int_equal(streamed.tau[c], burst.tau[c]);
    }
    for (size_t i = 0; i < streamed.statuses; ++i) {
        const struct pm3r_can_status_1_t *a = &streamed.status[i], *b = &burst.status[i];
        assert_int_equal(a->seq, b->seq);
        assert_int_equal(a->seq, i);
        assert_int_equal(a->q, b->q);
        assert_int_equal(a->qd, b->qd);
        assert_int_equal(a->qdd, b->qdd);
        assert_int_equal(a->tau, b->tau);
        assert_int_equal(a->power, b->power);
        assert_int_equal(a->theta_cmd, b->theta_cmd);
        assert_int_equal(a->omega_cmd, b->omega_cmd);
        assert_int_equal(a->tau_cmd, b->tau_cmd);
    }
    /* Between knots the interpolation moves the commands (the trajectory is not at rest):
     * the comparison above is not one of constants. */
    assert_true(streamed.omega[5] != streamed.omega[0] || streamed.theta[5] != streamed.theta[0]);
}

static void test_segments_f32(void **s)
{
    (void)s;
    same_outputs(PM3R_DRIVE_F32);
}

static void test_segments_q31(void **s)
{
    (void)s;
    same_outputs(PM3R_DRIVE_Q31);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_segments_f32),
               cmocka_unit_test(test_segments_q31))
