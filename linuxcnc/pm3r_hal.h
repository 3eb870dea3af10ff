/* pm3r_hal.h: the body of the HAL component pm3r_can (pm3r_can.comp), outside halcompile's
 * pin macros (which would rewrite any identifier named like a pin in the project's headers):
 * the socket, the machine and one servo period, in C11 with the project's warnings. One
 * instance per process (the component is a singleton). */
#ifndef PM3R_HAL_H
#define PM3R_HAL_H

#include <stddef.h>

/* What one period gives the component's output pins. */
typedef struct pm3r_hal_out {
    double o_pos_fb[3];    /* degrees */
    int o_amp_fault[3];
    int o_state[3], o_fault[3], o_why[3];
    double o_ferror[3];    /* rad */
    double o_tau_ff[3];    /* N*m */
    double o_theta[3];     /* rad */
    int o_fk_status;
    unsigned o_setpoints, o_rx, o_tx_errors;
} pm3r_hal_out;

/* Loads the machine, checks the configuration and opens the CAN FD socket on iface
 * (non-blocking). Returns 0, or -1 with one line in err. */
int pm3r_hal_setup(const char *iface, const char *machine, const char *profile, int period_us,
                   int lead_ms, int watchdog_ms, char *err, size_t err_len);

/* One servo period of period_ns: every frame received since the last, the frames to send,
 * the feedback. Returns 0, or -1 when period_ns is not the configured period (nothing is
 * sent; every amp-fault raised; err says so once). */
int pm3r_hal_period(long period_ns, const double cmd_deg[3], const int enable[3], int stop_now,
                    int ff_on, pm3r_hal_out *out, char *err, size_t err_len);

void pm3r_hal_cleanup(void);

#endif
