/* pm3r_port_cortexm.h: the pm3r port (pm3r_port.h) for a Cortex-M part.
 *
 * CAN: two mailboxes (pm3r_mailbox.h) stand between the drive and the CAN controller, so the
 * drive never touches a register. A board's CAN driver does three things:
 *   - its receive interrupt calls pm3r_cortexm_can_received() with each frame it read from
 *     the controller (a full mailbox drops the frame and counts it);
 *   - it defines pm3r_hal_can_tx_kick(), called after the drive queued a frame: if the
 *     controller has a free transmit buffer, take frames with pm3r_cortexm_can_next_tx() and
 *     write them; its transmit-complete interrupt takes the next ones the same way. The weak
 *     default does nothing (frames wait in the mailbox; the self-test image reads them there);
 *   - it defines pm3r_hal_servo_write() to hand each cycle's setpoints to the axis' servo
 *     loops (weak default: none).
 * Closed loop (the drive's own servo loops): the encoder interface calls
 * pm3r_cortexm_encoder_update() with each new count; the drive's torque lands in torque_raw
 * and in pm3r_hal_torque_write() (weak default: none), for the current loop.
 * Power stage: the drive reads pm3r_hal_power_fault() every control cycle (0: fine, else
 * the driver's own fault code, e.g. its fault register; weak default 0: a board without one).
 * Timer: the drive's clock comes from SysTick, free running at the CPU clock
 * (firmware/targets/common/systick.h), so compute times are CPU cycles / cpu_hz. The control
 * cycle is the board's: its cycle timer interrupt calls pm3r_cortexm_cycle() (real-time
 * mode), which takes the received frames and runs one cycle.
 * The caller provides the pm3r_cortexm_port (static storage); its frames never go through
 * the heap. */
#ifndef PM3R_PORT_CORTEXM_H
#define PM3R_PORT_CORTEXM_H

#include <stdint.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r/pm3r_port.h"
#include "pm3r_mailbox.h"

typedef struct pm3r_cortexm_port {
    pm3r_mailbox rx;        /* controller -> drive */
    pm3r_mailbox tx;        /* drive -> controller */
    uint32_t cpu_hz;        /* SysTick's clock */
    uint32_t last_count;    /* SysTick value at the previous clock read */
    uint32_t ns_per_tick_q16; /* ns per SysTick tick, units of 2^-16 ns */
    uint64_t ns_q16;        /* ns counted so far, units of 2^-16 ns */
    pm3r_servo_cmd servo;   /* the last cycle's setpoints */
    /* Closed loop: the encoder register (written by the board's encoder interface, read by
     * the drive once a cycle) and the torque register (written by the drive, read by the
     * current loop). One writer each; encoder_seq is written after encoder_count. */
    volatile int32_t encoder_count;
    volatile uint32_t encoder_seq;  /* bumped by each new count */
    uint32_t encoder_seq_used;      /* the seq of the count last returned */
    volatile int32_t torque_raw;    /* 2^-PM3R_TORQUE_FB (2^-27) N*m */
    volatile uint8_t torque_flags;  /* PM3R_TORQUE_ACTIVE | PM3R_TORQUE_HOLD */
} pm3r_cortexm_port;

/* Empties both mailboxes, starts SysTick free running and fills *port with this port's
 * functions and p as their context. */
void pm3r_cortexm_port_init(pm3r_cortexm_port *p, uint32_t cpu_hz, pm3r_port *port);

/* From the CAN receive interrupt: one received frame. Returns 0, or PM3R_PORT_ERR_AGAIN when
 * the rx mailbox is full (the frame is dropped and counted in p->rx.dropped). */
int pm3r_cortexm_can_received(pm3r_cortexm_port *p, const pm3r_can_frame *frame);

/* From the CAN driver's transmit side: the next frame to send. Returns 1 with *frame filled,
 * or 0 when nothing waits. */
int pm3r_cortexm_can_next_tx(pm3r_cortexm_port *p, pm3r_can_frame *frame);

/* From the board's encoder interface (a capture interrupt, or the cycle interrupt reading a
 * quadrature counter): one new count. */
void pm3r_cortexm_encoder_update(pm3r_cortexm_port *p, int32_t count);

/* From the cycle timer's interrupt (real-time mode): handles the received frames, then runs
 * one control cycle. */
void pm3r_cortexm_cycle(pm3r_drive *d);

/* Board hooks (weak defaults in pm3r_port_cortexm.c). */
void pm3r_hal_can_tx_kick(pm3r_cortexm_port *p);
void pm3r_hal_servo_write(const pm3r_servo_cmd *cmd);
void pm3r_hal_torque_write(int32_t tau_raw, uint8_t flags); /* to the current loop */
int32_t pm3r_hal_power_fault(void);                          /* the power stage: 0 or its fault code */

#endif
