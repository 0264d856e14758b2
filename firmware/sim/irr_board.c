/*
 * irr_board: the interreality device board around the real firmware, under simavr.
 *
 * Runs the built firmware (build/interreality.elf) on simavr's ATmega328P at
 * 16 MHz and wires up what the board has around the chip:
 *
 *   UART0  <-> a pseudo-terminal, whose slave path is printed as
 *              "pty PATH" on the first line of stdout (the host's serial
 *              backend opens it like /dev/ttyACM0). Bytes from the host are
 *              fed to the UART while its receive FIFO has room (XON/XOFF IRQs).
 *   PD2/PD3 <- a scripted quadrature encoder: from each START the host sends,
 *              the count follows a triangle wave of AMPL counts and PERIOD
 *              seconds of device time around the count at START,
 *              one x4 state change at a time (see --ampl, --period).
 *   TWI    <-> an MCP4725 DAC at address 0x60: every fast-mode write is acknowledged
 *              and its 12-bit code logged as "DAC CODE CYCLE" (one line each,
 *              flushed) to the file given by --dac-log.
 *
 * The simulated clock is held back to the wall clock (it never runs ahead of
 * real time); when the host machine is slower than that, the device simply
 * runs slower than real time, which the protocol tolerates (the device sets
 * the pace). Stops on SIGTERM or SIGINT, or after --seconds of device time.
 *
 * Build: `make sim` in firmware/ (gcc -std=gnu11 -I/usr/include/simavr ... -lsimavr -lm;
 * Debian packages simavr, libsimavr-dev). Written against simavr 1.6.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_twi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#define F_CPU_HZ 16000000UL
#define MCP4725_ADDR 0x60
#define EDGE_MIN_CYCLES 400 /* at most one encoder edge per 25 us: the ISRs keep up */
#define SLICE_CYCLES 1600   /* 100 us of device time between I/O polls */

static volatile sig_atomic_t stop_requested = 0;
static void on_signal(int sig) { (void)sig; stop_requested = 1; }

/* ---- board state ----------------------------------------------------------- */
static avr_t *avr;
static int pty_master = -1, pty_slave = -1;
static FILE *dac_log;

static uint8_t host_buf[4096];
static size_t host_len = 0, host_pos = 0;
static int uart_xon = 1;
static uint8_t dev_buf[8192];
static size_t dev_len = 0;

static char line[80];
static size_t line_len = 0;

/* encoder script */
static double ampl_counts = 200.0, period_s = 2.0;
static int scripting = 0;
static avr_cycle_count_t script_t0 = 0;
static long enc_pos = 0, enc_base = 0;
static avr_cycle_count_t last_edge = 0;
static avr_irq_t *pin_a, *pin_b;
static void set_pins(long pos, int force);

/* DAC */
static int dac_selected = 0, dac_index = 0;
static uint8_t dac_hi = 0;

/* ---- UART <-> pty ------------------------------------------------------------ */
static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    if (dev_len < sizeof dev_buf) dev_buf[dev_len++] = (uint8_t)value;
}
static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)value;
    (void)param;
    uart_xon = 1;
}
static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    if (value) uart_xon = 0;
}

/* The script restarts at each START line the host sends (watched, not altered). */
static void watch_host_byte(uint8_t c) {
    if (c == '\n') {
        line[line_len] = 0;
        if (!strncmp(line, "START ", 6)) {
            scripting = 1;
            script_t0 = avr->cycle;
            enc_base = enc_pos;
            set_pins(enc_pos, 1);
        }
        line_len = 0;
    } else if (line_len < sizeof line - 1) {
        line[line_len++] = (char)c;
    }
}

static void pump_host(void) {
    if (host_pos == host_len) {
        host_pos = host_len = 0;
        ssize_t n = read(pty_master, host_buf, sizeof host_buf);
        if (n > 0) host_len = (size_t)n;
    }
    avr_irq_t *in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    while (uart_xon && host_pos < host_len) {
        uint8_t c = host_buf[host_pos++];
        watch_host_byte(c);
        avr_raise_irq(in, c);
    }
}

static void pump_device(void) {
    size_t done = 0;
    while (done < dev_len) {
        ssize_t n = write(pty_master, dev_buf + done, dev_len - done);
        if (n <= 0) break; /* nobody reading: the bytes are lost, as on a real line */
        done += (size_t)n;
    }
    dev_len = 0;
}

/* ---- encoder ----------------------------------------------------------------- */
/* x4 Gray sequence of (A, B) that the firmware's table counts upwards: 00, 01, 11, 10.
   Count 0 is (1, 1), the lines' idle state with the firmware's pull-ups (simavr pulls
   an undriven input with PORT set high); only the pin that changes is driven. */
static void set_pins(long pos, int force) {
    static const uint8_t A[4] = {0, 0, 1, 1}, B[4] = {0, 1, 1, 0};
    static int last = -1;
    int k = (int)((((pos + 2) % 4) + 4) % 4);
    if (force || last < 0 || A[k] != A[last]) avr_raise_irq(pin_a, A[k]);
    if (force || last < 0 || B[k] != B[last]) avr_raise_irq(pin_b, B[k]);
    last = k;
}

static long script_target(void) {
    double t = (double)(avr->cycle - script_t0) / (double)F_CPU_HZ;
    double u = fmod(t / period_s, 1.0); /* triangle: 0 -> +1 -> 0 -> -1 -> 0 */
    double tri = u < 0.25 ? 4 * u : (u < 0.75 ? 2 - 4 * u : 4 * u - 4);
    return enc_base + lround(ampl_counts * tri);
}

static void step_encoder(void) {
    if (!scripting || avr->cycle - last_edge < EDGE_MIN_CYCLES) return;
    long target = script_target();
    if (target == enc_pos) return;
    enc_pos += target > enc_pos ? 1 : -1;
    set_pins(enc_pos, 0);
    last_edge = avr->cycle;
}

/* ---- MCP4725 on the TWI bus ------------------------------------------------------- */
static void twi_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    avr_twi_msg_irq_t v;
    v.u.v = value;
    avr_irq_t *reply = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
    if (v.u.twi.msg & TWI_COND_STOP) {
        dac_selected = 0;
        dac_index = 0;
    }
    if (v.u.twi.msg & TWI_COND_START) {
        dac_index = 0;
        dac_selected = (v.u.twi.addr >> 1) == MCP4725_ADDR && !(v.u.twi.addr & 1);
        if (dac_selected) avr_raise_irq(reply, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
    }
    if (dac_selected && (v.u.twi.msg & TWI_COND_WRITE)) {
        avr_raise_irq(reply, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
        /* fast mode: [0 0 PD1 PD0 D11..D8] [D7..D0], repeatable in one transaction */
        if (dac_index % 2 == 0) {
            dac_hi = v.u.twi.data;
        } else {
            unsigned code = ((unsigned)(dac_hi & 0x0F) << 8) | v.u.twi.data;
            if (dac_log) {
                fprintf(dac_log, "DAC %u %llu\n", code, (unsigned long long)avr->cycle);
                fflush(dac_log);
            }
        }
        dac_index++;
    }
}

/* ---- pty ------------------------------------------------------------------------- */
static void open_pty(void) {
    pty_master = posix_openpt(O_RDWR | O_NOCTTY);
    if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) {
        perror("irr_board: pty");
        exit(1);
    }
    const char *name = ptsname(pty_master);
    pty_slave = open(name, O_RDWR | O_NOCTTY); /* held open: the master never sees EOF */
    struct termios tio;
    if (pty_slave < 0 || tcgetattr(pty_slave, &tio)) {
        perror("irr_board: pty slave");
        exit(1);
    }
    cfmakeraw(&tio);
    tcsetattr(pty_slave, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    printf("pty %s\n", name);
    fflush(stdout);
}

static double wall_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void usage(const char *argv0) {
    fprintf(stderr,
            "usage: %s FIRMWARE.elf [--dac-log FILE] [--ampl COUNTS] [--period S] "
            "[--seconds S]\n",
            argv0);
    exit(2);
}

int main(int argc, char **argv) {
    const char *elf = NULL, *log_path = NULL;
    double seconds = 0.0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--dac-log") && i + 1 < argc) log_path = argv[++i];
        else if (!strcmp(argv[i], "--ampl") && i + 1 < argc) ampl_counts = atof(argv[++i]);
        else if (!strcmp(argv[i], "--period") && i + 1 < argc) period_s = atof(argv[++i]);
        else if (!strcmp(argv[i], "--seconds") && i + 1 < argc) seconds = atof(argv[++i]);
        else if (argv[i][0] == '-') usage(argv[0]);
        else elf = argv[i];
    }
    if (!elf || !(period_s > 0) || !(ampl_counts >= 0)) usage(argv[0]);
    if (log_path && !(dac_log = fopen(log_path, "w"))) {
        perror(log_path);
        return 1;
    }

    elf_firmware_t f;
    memset(&f, 0, sizeof f);
    if (elf_read_firmware(elf, &f)) {
        fprintf(stderr, "irr_board: cannot read %s\n", elf);
        return 1;
    }
    f.frequency = F_CPU_HZ;
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "irr_board: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &f);

    /* no console echo of the UART, no usleep() while the firmware polls it */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            uart_xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            uart_xoff_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_hook,
                            NULL);
    pin_a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2);
    pin_b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 3);
    set_pins(0, 1);

    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);
    open_pty();

    double t_wall0 = wall_s();
    avr_cycle_count_t next_poll = 0;
    int state = cpu_Running;
    while (!stop_requested && state != cpu_Done && state != cpu_Crashed) {
        state = avr_run(avr);
        step_encoder();
        if (avr->cycle < next_poll) continue;
        next_poll = avr->cycle + SLICE_CYCLES;
        pump_device();
        pump_host();
        double t_dev = (double)avr->cycle / (double)F_CPU_HZ;
        if (seconds > 0 && t_dev >= seconds) break;
        double ahead = t_dev - (wall_s() - t_wall0);
        if (ahead > 0.0005) {
            struct timespec ts = {0, (long)(ahead * 1e9)};
            nanosleep(&ts, NULL); /* never ahead of the wall clock */
        }
    }
    pump_device();
    if (state == cpu_Crashed) {
        fprintf(stderr, "irr_board: the firmware crashed at cycle %llu\n",
                (unsigned long long)avr->cycle);
        return 1;
    }
    return 0;
}
