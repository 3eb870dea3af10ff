/* test_drive_rt_timing.c: the real-time timing the host sets over the bus (SET_MODE's
 * watchdog_ms and lead_ms, pm3r.dbc) and how the drive's clock follows the stream with it (the
 * first setpoint after ENABLE sets the clock to its time less the lead), for both core
 * variants, through the fake port with the test as the cycle timer. Default config: cycle
 * 100 us, watchdog 5000 us, lead 0. On the wire watchdog_ms is whole ms and lead_ms steps of
 * 4 ms (raw 1 = 4 ms). Every expected time is worked out in the test's comment from
 * the rules in pm3r_drive.h. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "test_main.h"

static pm3r_drive drive;
static fake_port port;

static const pm3r_drive_variant VARIANTS[] = {PM3R_DRIVE_F32, PM3R_DRIVE_Q31};
#define N_VARIANTS (sizeof VARIANTS / sizeof VARIANTS[0])

static int init(pm3r_drive_variant v, pm3r_drive_timing timing, uint32_t cycle_us)
{
    pm3r_port p;
    pm3r_drive_config c;
    fake_port_alone(&port, &p, &c);
    c.variant = v;
    c.timing = timing;
    c.cycle_period_us = cycle_us;
    const pm3r_machine_entry *e = pm3r_machine_by_name("default");
    assert_non_null(e);
    const int rc = pm3r_drive_init(&drive, &c, &e->machine, &p);
    return rc != PM3R_DRIVE_OK ? rc : pm3r_drive_start(&drive);
}

/* SET_MODE with the timing fields (raw: watchdog ms, lead in 4 ms steps; so out-of-range
 * values can be sent too). */
static void set_mode(unsigned output_mode, unsigned watchdog_ms, unsigned lead_raw, unsigned token)
{
    const struct pm3r_can_command_1_t c = {.command = (uint8_t)PM3R_DRIVE_CMD_SET_MODE,
                                           .output_mode = (uint8_t)output_mode, .token = (uint8_t)token,
                                           .watchdog_ms = (uint16_t)watchdog_ms, .lead_ms = (uint8_t)lead_raw};
    uint8_t buf[PM3R_CAN_COMMAND_1_LENGTH];
    assert_int_equal(pm3r_can_command_1_pack(buf, &c, sizeof buf), (int)PM3R_CAN_COMMAND_1_LENGTH);
    pm3r_can_frame f;
    fake_fd_frame(&f, PM3R_CAN_COMMAND_1_FRAME_ID, buf, (uint8_t)sizeof buf);
    fake_send_frame(&drive, &port, &f);
}

/* The newest heartbeat's last_result, with its token checked. */
static unsigned last_result(unsigned token)
{
    struct pm3r_can_heartbeat_1_t hb;
    assert_int_equal(fake_port_heartbeat(&port, PM3R_CAN_HEARTBEAT_1_FRAME_ID, FAKE_LAST, &hb), 0);
    assert_int_equal(hb.token, token);
    return hb.last_result;
}

/* SET_MODE, answered with `result` (the acknowledging heartbeat's, token checked). */
static void set_mode_answered(unsigned output_mode, unsigned watchdog_ms, unsigned lead_raw, unsigned token,
                              unsigned result)
{
    set_mode(output_mode, watchdog_ms, lead_raw, token);
    assert_int_equal(last_result(token), result);
}

static struct pm3r_can_status_1_t status_at(size_t index)
{
    struct pm3r_can_status_1_t st;
    assert_int_equal(fake_port_status(&port, PM3R_CAN_STATUS_1_FRAME_ID, index, &st), 0);
    return st;
}

/* The drive's watchdog and lead now, us. */
static void expect_timing(uint32_t watchdog_us, uint32_t lead_us)
{
    assert_int_equal(drive.config.watchdog_us, watchdog_us);
    assert_int_equal(drive.config.lead_us, lead_us);
}

/* A drive on a 100 us cycle, SET_MODE with watchdog_ms and lead_raw answered OK (0, 0: the
 * default watchdog, no lead), ENABLE, the captured frames forgotten. */
static void enabled(pm3r_drive_variant v, pm3r_drive_timing timing, unsigned watchdog_ms, unsigned lead_raw)
{
    assert_int_equal(init(v, timing, 100u), 0);
    set_mode_answered(PM3R_DRIVE_MODE_FEEDFORWARD, watchdog_ms, lead_raw, 1u, PM3R_DRIVE_RESULT_OK);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 2u);
    fake_port_clear_tx(&port);
}

static void inject_setpoint(uint16_t seq, uint32_t t_us)
{
    double v[4][3];
    fake_coning((double)t_us * 1e-6, v);
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, seq, t_us, v[0], v[1], v[2], v[3]), 0);
    fake_send_frame(&drive, &port, &f);
}

/* SET_MODE in IDLE takes the watchdog and the lead (raw 50 = 200 ms); a watchdog of 0 keeps the one in
 * force while the lead is taken as sent (0: the clock starts at the first setpoint's time). */
static void test_set_mode_sets_watchdog_and_lead(void **s)
{
    (void)s;
    for (size_t v = 0; v < N_VARIANTS; ++v) {
        assert_int_equal(init(VARIANTS[v], PM3R_DRIVE_REALTIME, 100u), 0);
        set_mode_answered(PM3R_DRIVE_MODE_FEEDFORWARD, 60u, 50u, 7u, PM3R_DRIVE_RESULT_OK);
        expect_timing(60000u, 200000u);
        set_mode_answered(PM3R_DRIVE_MODE_FEEDFORWARD, 0u, 0u, 8u, PM3R_DRIVE_RESULT_OK);
        expect_timing(60000u, 0u);
    }
}

/* What cannot work is INVALID and changes nothing (the output mode neither): a watchdog past
 * the DBC's range (10001 ms; also counted as bad range), a watchdog under two cycles (1 ms on a
 * 1 ms cycle), a lead that is not whole cycles (4 ms on a 300 us cycle, where 12 ms is); and
 * SET_MODE outside IDLE is refused. */
static void test_set_mode_refuses_what_cannot_work(void **s)
{
    (void)s;
    for (size_t v = 0; v < N_VARIANTS; ++v) {
        assert_int_equal(init(VARIANTS[v], PM3R_DRIVE_REALTIME, 1000u), 0);
        const uint32_t bad_range0 = drive.cnt.bad_range;
        set_mode_answered(PM3R_DRIVE_MODE_POSITION, 10001u, 0u, 1u, PM3R_DRIVE_RESULT_INVALID);
        assert_int_equal(drive.cnt.bad_range, bad_range0 + 1u);
        set_mode_answered(PM3R_DRIVE_MODE_POSITION, 1u, 0u, 3u, PM3R_DRIVE_RESULT_INVALID);
        expect_timing(5000u, 0u);
        assert_int_equal(drive.output_mode, PM3R_DRIVE_MODE_FEEDFORWARD);

        assert_int_equal(init(VARIANTS[v], PM3R_DRIVE_REALTIME, 300u), 0);
        set_mode_answered(PM3R_DRIVE_MODE_FEEDFORWARD, 10u, 1u, 4u, PM3R_DRIVE_RESULT_INVALID);
        set_mode_answered(PM3R_DRIVE_MODE_FEEDFORWARD, 10u, 3u, 5u, PM3R_DRIVE_RESULT_OK); /* 12000 us = 40 cycles */
        assert_int_equal(drive.config.lead_us, 12000u);

        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 6u);
        set_mode_answered(PM3R_DRIVE_MODE_FEEDFORWARD, 20u, 0u, 9u, PM3R_DRIVE_RESULT_REFUSED_STATE);
        expect_timing(10000u, 12000u);
    }
}

/* Lead 4 ms, setpoints 0..4 at 10000 .. 14000 us, each sent 4 ms before its time on the drive's
 * clock: setpoint 0 sets the clock to 6000; the host sends setpoint k when the clock reads
 * 6000 + 1000 k. Cycles 6000 .. 9900 (40) give the safe output (hold, tau 0) and report nothing;
 * the cycle at 10000 + 1000 k reports setpoint k at its own time; no cycle underruns, since the
 * setpoint after the clock is always there. 81 cycles, 6000 .. 14000. */
static void test_lead_sets_the_clock_before_the_first_setpoint(void **s)
{
    (void)s;
    for (size_t v = 0; v < N_VARIANTS; ++v) {
        enabled(VARIANTS[v], PM3R_DRIVE_REALTIME, 5u, 1u);
        uint16_t sent = 0u;
        for (int n = 0; n <= 80; ++n) {
            const uint32_t clock = 6000u + 100u * (uint32_t)n;
            while (sent < 5u && 6000u + 1000u * sent <= clock) {
                inject_setpoint(sent, 10000u + 1000u * sent);
                ++sent;
            }
            if (n == 0) {
                assert_int_equal(drive.next_cycle_us, 6000u);
            }
            assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
            assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
            if (n < 40) {
                assert_int_equal(port.servo.active, 1);
                assert_int_equal(port.servo.hold, 1);
                assert_int_equal(port.servo.tau_raw, 0);
                assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 0u);
            }
        }
        assert_int_equal(drive.cnt.underrun, 0u);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 5u);
        for (size_t k = 0; k < 5u; ++k) {
            const struct pm3r_can_status_1_t st = status_at(k);
            assert_int_equal(st.seq, k);
            assert_int_equal(st.time_us, 10000u + 1000u * k);
            assert_int_equal(st.flag_underrun, 0u);
        }
        assert_int_equal(port.servo.hold, 0);
    }
}

/* The lead a host without a real-time kernel needs at 1 kHz (docs/protocol.md: a host up to
 * 20 ms late, lead 24 ms = raw 6, watchdog 22 ms): setpoint k (time 30000 + 1000 k) comes when
 * the clock reads its time less 24 ms, so 25 are in the drive at once (the one behind the
 * clock, 24 ahead). Every one is taken (none refused for a full buffer), each answered at its
 * time, no underrun. With 8 knots the ninth was refused. */
static void test_a_24_ms_lead_at_1_khz_fits_the_buffer(void **s)
{
    (void)s;
    for (size_t v = 0; v < N_VARIANTS; ++v) {
        enabled(VARIANTS[v], PM3R_DRIVE_REALTIME, 22u, 6u);
        const uint16_t total = 60u;
        uint16_t sent = 0u;
        inject_setpoint(sent++, 30000u);
        assert_int_equal(drive.next_cycle_us, 6000u); /* 30000 - 24000 */
        while (drive.next_cycle_us <= 30000u + 1000u * (total - 1u)) {
            const uint32_t clock = drive.next_cycle_us;
            while (sent < total && 30000u + 1000u * sent <= clock + 24000u) {
                inject_setpoint(sent, 30000u + 1000u * sent);
                ++sent;
            }
            assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
            assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        }
        assert_int_equal(drive.cnt.refused, 0u);
        assert_int_equal(drive.cnt.setpoints, total);
        assert_int_equal(drive.cnt.underrun, 0u);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), total);
        for (size_t k = 0; k < total; ++k) {
            const struct pm3r_can_status_1_t st = status_at(k);
            assert_int_equal(st.seq, k);
            assert_int_equal(st.time_us, 30000u + 1000u * k);
        }
    }
}

/* The same stream with lead 0 (the clock starts at setpoint 0's own time, 10000): the host's
 * setpoint 1, sent 4 ms ahead as above, would have had to come at once; coming 100 us later
 * (after the cycle at 10000), the cycle at 10100 finds no setpoint after its time: an underrun,
 * flagged in the status of setpoint 1. This is what the lead is for. */
static void test_no_lead_underruns_on_a_late_second_setpoint(void **s)
{
    (void)s;
    for (size_t v = 0; v < N_VARIANTS; ++v) {
        enabled(VARIANTS[v], PM3R_DRIVE_REALTIME, 0u, 0u);
        inject_setpoint(0u, 10000u);
        assert_int_equal(drive.next_cycle_us, 10000u);
        (void)pm3r_drive_tick(&drive); /* 10000: reports setpoint 0 */
        (void)pm3r_drive_tick(&drive); /* 10100: underrun */
        inject_setpoint(1u, 11000u);
        for (int n = 0; n < 9; ++n) {
            (void)pm3r_drive_tick(&drive); /* 10200 .. 11000 */
        }
        assert_int_equal(drive.cnt.underrun, 1u);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 2u);
        assert_int_equal(status_at(1).flag_underrun, 1u);
    }
}

/* Lead 4 ms, watchdog 5 ms, only setpoint 0 (at 10000): the clock starts at 6000; the lead's
 * cycles are no underruns and not under the stream's watchdog (the clock is before the newest
 * setpoint); from 10100 each cycle holds setpoint 0 (an underrun) until the clock is more than
 * 5000 us past it: the fault at 15100, detail 5100, after 50 underruns (10100 .. 15000) plus
 * the faulting cycle's own. */
static void test_watchdog_counts_from_the_newest_setpoint_not_the_lead(void **s)
{
    (void)s;
    for (size_t v = 0; v < N_VARIANTS; ++v) {
        enabled(VARIANTS[v], PM3R_DRIVE_REALTIME, 5u, 1u);
        inject_setpoint(0u, 10000u);
        int n = 0;
        while (drive.state == PM3R_DRIVE_ENABLED && n < 1000) {
            (void)pm3r_drive_tick(&drive);
            ++n;
        }
        assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_WATCHDOG);
        assert_int_equal(n, 92); /* 6000 .. 15100 */
        assert_int_equal(drive.cnt.underrun, 51u);
        struct pm3r_can_fault_1_t ft;
        assert_int_equal(fake_port_fault(&port, PM3R_CAN_FAULT_1_FRAME_ID, 0u, &ft), 0);
        assert_int_equal(ft.time_us, 15100u);
        assert_int_equal(ft.detail, 5100);
    }
}

/* The watchdog set over the bus governs the wait for the first setpoint too: 20 ms, ENABLE at
 * drive time 0 (no tick before it), the cycles 0 .. 20000 hold (201), the one at 20100 faults. */
static void test_set_watchdog_governs_the_first_setpoint_wait(void **s)
{
    (void)s;
    for (size_t v = 0; v < N_VARIANTS; ++v) {
        enabled(VARIANTS[v], PM3R_DRIVE_REALTIME, 20u, 0u);
        for (int n = 0; n < 201; ++n) {
            (void)pm3r_drive_tick(&drive);
            assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        }
        (void)pm3r_drive_tick(&drive);
        assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
        assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_WATCHDOG);
    }
}

/* Lockstep has no clock of its own: the lead is ignored there, and setpoint 0 is answered at
 * once at its own time. */
static void test_lockstep_ignores_the_lead(void **s)
{
    (void)s;
    for (size_t v = 0; v < N_VARIANTS; ++v) {
        enabled(VARIANTS[v], PM3R_DRIVE_LOCKSTEP, 5u, 1u);
        inject_setpoint(0u, 10000u);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 1u);
        assert_int_equal(status_at(0).time_us, 10000u);
        assert_int_equal(drive.now_us, 10000u);
    }
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_set_mode_sets_watchdog_and_lead),
               cmocka_unit_test(test_set_mode_refuses_what_cannot_work),
               cmocka_unit_test(test_lead_sets_the_clock_before_the_first_setpoint),
               cmocka_unit_test(test_a_24_ms_lead_at_1_khz_fits_the_buffer),
               cmocka_unit_test(test_no_lead_underruns_on_a_late_second_setpoint),
               cmocka_unit_test(test_watchdog_counts_from_the_newest_setpoint_not_the_lead),
               cmocka_unit_test(test_set_watchdog_governs_the_first_setpoint_wait),
               cmocka_unit_test(test_lockstep_ignores_the_lead))
