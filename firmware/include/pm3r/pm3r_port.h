/* pm3r_port.h: what the pm3r drive application (pm3r_drive.h) needs from the machine it runs
 * on, by role: the bus (a CAN FD interface), the clock (to time its steps), the axis I/O (the
 * servo loops to hand its setpoints to, the power stage's fault, and in closed-loop mode the
 * axis' encoder and motor torque) and an optional parameter store. Each role is a struct of
 * function pointers plus a context pointer, as littlefs's lfs_config: the application never
 * calls the hardware or the OS itself.
 *
 * Ports in this repository:
 *   firmware/port/linux/    SocketCAN (raw CAN FD socket), timerfd, the pm3r-drive program
 *   firmware/port/cortexm/  a mailbox abstraction over the CAN controller, SysTick clock
 *   tests/support/fake_port a queue-backed fake that injects faults, for the unit tests
 *
 * The cycle timer is the port's side of the contract: in real-time mode the port calls
 * pm3r_drive_tick once per control cycle (timerfd expiry, timer interrupt); in lockstep mode
 * the setpoints' time stamps drive the cycles and the port only calls pm3r_drive_poll when
 * frames arrive. Every callback is called from the thread (or interrupt level) that calls the
 * pm3r_drive functions, never concurrently. */
#ifndef PM3R_PORT_H
#define PM3R_PORT_H

#include <stddef.h>
#include <stdint.h>

/* Largest CAN FD payload, bytes. */
#define PM3R_CAN_MAX_LEN 64u

/* pm3r_can_frame.flags */
#define PM3R_CAN_FLAG_FD 0x01u  /* a CAN FD frame (else classic CAN) */
#define PM3R_CAN_FLAG_BRS 0x02u /* CAN FD bit-rate switch */
#define PM3R_CAN_FLAG_EXT 0x04u /* 29-bit extended identifier */
#define PM3R_CAN_FLAG_RTR 0x08u /* classic remote request (no data) */
#define PM3R_CAN_FLAG_ERR 0x10u /* an error frame reported by the controller */

/* One frame as the application sees it, whatever the controller. */
typedef struct pm3r_can_frame {
    uint32_t id;                    /* 11-bit (or, with PM3R_CAN_FLAG_EXT, 29-bit) identifier */
    uint8_t len;                    /* payload bytes: 0..8, 12, 16, 20, 24, 32, 48 or 64 */
    uint8_t flags;                  /* PM3R_CAN_FLAG_* */
    uint8_t data[PM3R_CAN_MAX_LEN]; /* bytes past len are zero on send */
} pm3r_can_frame;

/* Negative results of the port's functions. Their numbers are apart from the drive's own
 * (pm3r_drive_err, which lists these too), so that one negative code has one meaning wherever
 * a drive call hands a port's result on; pm3r_drive_err_str names each. */
typedef enum pm3r_port_err {
    PM3R_PORT_ERR_AGAIN = -16, /* the transmit queue is full: try later (the frame is dropped) */
    PM3R_PORT_ERR_IO = -17,    /* the controller or the OS reported an error */
    PM3R_PORT_ERR_DOWN = -18   /* the interface is down or gone */
} pm3r_port_err;

/* What one control cycle hands to the axis' servo loops. */
typedef struct pm3r_servo_cmd {
    float theta;    /* rad, motor angle setpoint: 2 pi q / lead */
    float omega;    /* rad/s, motor speed setpoint: 2 pi qd / lead */
    float tau;      /* N*m, torque feedforward at the motor shaft */
    uint8_t active; /* 1: servo on and following these; 0: servo off (IDLE, BOOT) */
    uint8_t hold;   /* 1: the safe output after a fault (hold theta, omega 0, tau 0) */
    /* The same three setpoints in fixed point, in the Status frame's units (theta_cmd,
     * omega_cmd, tau_cmd), for servo loops without an FPU. Both core variants fill these; only
     * the float drive fills the floats above (a q31 drive leaves them 0: its control cycle has
     * no float). */
    int32_t theta_raw;  /* rad, LSB 2^-20 */
    int32_t omega_raw;  /* rad/s, LSB 2^-17 */
    int32_t tau_raw;    /* N*m, LSB 2^-PM3R_TORQUE_FB (2^-27) */
    uint8_t saturated;  /* bit 0, 1, 2: theta_raw, omega_raw, tau_raw was clamped to int32 */
} pm3r_servo_cmd;

/* The port by role. Each role has its own context, so that a port may keep them in different
 * objects (a CAN driver, a timer, a motor controller board). */

/* The bus: a CAN FD interface. Both functions required. */
typedef struct pm3r_port_bus {
    void *context;
    /* Queues one frame for transmission without blocking. Returns 0, or a negative
     * pm3r_port_err (the frame is dropped; the drive counts it in cnt_tx_error). */
    int (*send)(void *context, const pm3r_can_frame *frame);
    /* Takes the oldest received frame without blocking. Returns 1 with *frame filled, 0 when
     * none is waiting, or a negative pm3r_port_err. */
    int (*recv)(void *context, pm3r_can_frame *frame);
} pm3r_port_bus;

/* The clock: a free-running nanosecond count (wraps at 2^32), read around each status step
 * to report its compute time. ns may be NULL: compute times then read 0. */
typedef struct pm3r_port_clock {
    void *context;
    uint32_t (*ns)(void *context);
} pm3r_port_clock;

/* The axis I/O: the actuator (the servo loops' setpoints, and in closed loop the motor
 * torque), the encoder and the power stage of this axis. Every torque crosses the port in
 * one unit, 2^-PM3R_TORQUE_FB N*m (the Status frame's tau). */
typedef struct pm3r_port_axis {
    void *context;
    /* Takes one cycle's setpoints for the servo loops; called once per control cycle and at
     * once when a fault puts the safe output in place. Required. */
    void (*servo_write)(void *context, const pm3r_servo_cmd *cmd);
    /* The power stage's state, read every control cycle and at ENABLE: 0 when it can drive
     * the motor, else its own nonzero fault code (overcurrent, undervoltage, a driver chip's
     * fault register: the port's choice), which the drive reports as the detail of fault
     * POWER_STAGE with torque 0 (pm3r_drive.h). Required. */
    int32_t (*fault)(void *context);
    /* Closed loop only (pm3r_drive_config.closed_loop; both may be NULL in open loop, and
     * pm3r_drive_init refuses a closed-loop drive without them). Called once per control
     * cycle, encoder_read first. */
    /* This axis' encoder count (absolute, theta = count 2 pi / cpr; wraps modulo 2^32).
     * Returns 1 with *count set to a count newer than the last one returned, 0 when none new
     * came (in lockstep: within the port's bounded wait; the drive then faults ENCODER), or a
     * negative pm3r_port_err. */
    int (*encoder_read)(void *context, int32_t *count);
    /* The torque to hold over this cycle, tau_raw in 2^-PM3R_TORQUE_FB N*m, flags
     * PM3R_TORQUE_ACTIVE | PM3R_TORQUE_HOLD. */
    void (*torque_write)(void *context, int32_t tau_raw, uint8_t flags);
} pm3r_port_axis;

/* The parameter store. Optional (write NULL: sets live in RAM only). Stores a parameter set
 * about to be put in force (pm3r_param.h: n bytes, its ID), so that the drive boots with it.
 * Returns 0, or negative: the set is refused (STORE_FAILED) and nothing changes, the store's
 * old set included. Called by pm3r_param_work, outside the control cycle. */
typedef struct pm3r_port_store {
    void *context;
    int (*write)(void *context, const uint8_t *set, size_t n, uint32_t id);
} pm3r_port_store;

typedef struct pm3r_port {
    pm3r_port_bus bus;
    pm3r_port_clock clock;
    pm3r_port_axis axis;
    pm3r_port_store store;
} pm3r_port;

/* torque_write flags */
#define PM3R_TORQUE_ACTIVE 0x01u /* the servo is on (else the motor is off: no torque) */
#define PM3R_TORQUE_HOLD 0x02u   /* the safe state: holding the angle measured at a fault */
/* The port's torque LSB, 2^-27 N*m: pm3r_servo_cmd.tau_raw's and torque_write's. */
#define PM3R_TORQUE_FB 27

#endif
