/* pm3r_port_cortexm.c: the Cortex-M port (pm3r_port_cortexm.h): mailboxes for CAN, SysTick
 * for the clock, weak board hooks for the controller and the servo loops. */
#include "pm3r_port_cortexm.h"

#include "systick.h"

__attribute__((weak)) void pm3r_hal_can_tx_kick(pm3r_cortexm_port *p)
{
    (void)p;
}

__attribute__((weak)) void pm3r_hal_servo_write(const pm3r_servo_cmd *cmd)
{
    (void)cmd;
}

__attribute__((weak)) void pm3r_hal_torque_write(int32_t tau_raw, uint8_t flags)
{
    (void)tau_raw;
    (void)flags;
}

__attribute__((weak)) int32_t pm3r_hal_power_fault(void)
{
    return 0;
}

static int32_t power_fault(void *context)
{
    (void)context;
    return pm3r_hal_power_fault();
}

static int encoder_read(void *context, int32_t *count)
{
    pm3r_cortexm_port *p = context;
    const uint32_t seq = p->encoder_seq;
    if (seq == p->encoder_seq_used) {
        return 0;
    }
    __asm__ volatile("" ::: "memory"); /* the count after its seq, as the writer wrote them */
    *count = p->encoder_count;
    p->encoder_seq_used = seq;
    return 1;
}

static void torque_write(void *context, int32_t tau_raw, uint8_t flags)
{
    pm3r_cortexm_port *p = context;
    p->torque_raw = tau_raw;
    p->torque_flags = flags;
    pm3r_hal_torque_write(tau_raw, flags);
}

void pm3r_cortexm_encoder_update(pm3r_cortexm_port *p, int32_t count)
{
    p->encoder_count = count;
    __asm__ volatile("" ::: "memory");
    p->encoder_seq = p->encoder_seq + 1u;
}

static int can_send(void *context, const pm3r_can_frame *frame)
{
    pm3r_cortexm_port *p = context;
    const int rc = pm3r_mailbox_push(&p->tx, frame);
    pm3r_hal_can_tx_kick(p);
    return rc;
}

static int can_recv(void *context, pm3r_can_frame *frame)
{
    pm3r_cortexm_port *p = context;
    return pm3r_mailbox_pop(&p->rx, frame);
}

/* ns = ticks * 1e9 / cpu_hz, as the elapsed ticks times ns_per_tick_q16 (1e9 / cpu_hz in
 * units of 2^-16 ns) summed in ns_q16: a 32x32 -> 64 multiply per read instead of a 64-bit
 * division (the drive reads the clock twice around a reported step). Exact for a clock that
 * divides 2^16 * 1e9 (the mps2 boards' 25 MHz, the micro:bit's 16 MHz); else within
 * 2^-17 ns per tick. Reads must come less than 2^24 ticks apart to count every tick (0.67 s
 * at 25 MHz). */
static uint32_t clock_ns(void *context)
{
    pm3r_cortexm_port *p = context;
    const uint32_t now = pm3r_systick_now();
    p->ns_q16 += (uint64_t)pm3r_systick_elapsed(p->last_count, now) * p->ns_per_tick_q16;
    p->last_count = now;
    return (uint32_t)(p->ns_q16 >> 16);
}

static void servo_write(void *context, const pm3r_servo_cmd *cmd)
{
    pm3r_cortexm_port *p = context;
    p->servo = *cmd;
    pm3r_hal_servo_write(cmd);
}

void pm3r_cortexm_port_init(pm3r_cortexm_port *p, uint32_t cpu_hz, pm3r_port *port)
{
    pm3r_mailbox_init(&p->rx);
    pm3r_mailbox_init(&p->tx);
    p->cpu_hz = cpu_hz;
    /* 2^16 * 1e9 / cpu_hz rounded, held in 32 bits for any clock from 15.3 kHz up. */
    const uint64_t q16 = cpu_hz > 0u ? ((UINT64_C(1000000000) << 16) + cpu_hz / 2u) / cpu_hz : 0u;
    p->ns_per_tick_q16 = q16 > UINT32_MAX ? UINT32_MAX : (uint32_t)q16;
    p->ns_q16 = 0u;
    pm3r_systick_start();
    p->last_count = pm3r_systick_now();
    p->servo = (pm3r_servo_cmd){0};
    p->encoder_count = 0;
    p->encoder_seq = 0u;
    p->encoder_seq_used = 0u;
    p->torque_raw = 0;
    p->torque_flags = 0u;
    *port = (pm3r_port){
        .bus = {.context = p, .send = can_send, .recv = can_recv},
        .clock = {.context = p, .ns = clock_ns},
        .axis = {.context = p, .servo_write = servo_write, .fault = power_fault, .encoder_read = encoder_read,
                 .torque_write = torque_write},
        .store = {.context = NULL, .write = NULL},
    };
}

int pm3r_cortexm_can_received(pm3r_cortexm_port *p, const pm3r_can_frame *frame)
{
    return pm3r_mailbox_push(&p->rx, frame);
}

int pm3r_cortexm_can_next_tx(pm3r_cortexm_port *p, pm3r_can_frame *frame)
{
    return pm3r_mailbox_pop(&p->tx, frame);
}

void pm3r_cortexm_cycle(pm3r_drive *d)
{
    (void)pm3r_drive_poll(d);
    (void)pm3r_drive_tick(d);
}
