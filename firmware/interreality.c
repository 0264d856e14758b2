/*
 * interreality device firmware for an Arduino Uno or Nano (ATmega328P, 16 MHz).
 *
 * A quadrature encoder on INT0/INT1 (pins D2, D3) is counted in x4 mode; an
 * MCP4725 12-bit I2C DAC (address 0x60, on A4 = SDA, A5 = SCL) drives the
 * actuator's amplifier. Timer1 ticks every dt (set by START); at each tick
 * the count is sent as "S seq t_us count late"; the host answers
 * "D seq code", applied at once and held. Without a reply for
 * IRR_WATCHDOG_SAMPLES samples the DAC goes to its zero code (mid-scale: a
 * unipolar DAC behind a bipolar amplifier) and sampling stops ("W seq").
 * The protocol is rig/protocol.json; protocol.h is generated from it.
 *
 * Plain avr-libc, no Arduino core: build with `make` (avr-gcc).
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <util/twi.h>

#include "protocol.h"

#ifndef F_CPU
#define F_CPU 16000000UL
#endif

#define COUNTS_PER_REV 4096L
#define DAC_ADDR 0x60
#define DAC_ZERO 2048
#define DAC_MAX 4095
#define DEFAULT_DT_US 35000UL

static volatile int32_t enc_count = 0;
static volatile uint8_t enc_state = 0;
static volatile uint8_t tick = 0;
static uint32_t dt_us = DEFAULT_DT_US;
static uint32_t seq = 0;
static int32_t last_reply = -1;
static uint32_t late = 0;
static uint8_t running = 0;

/* ---- encoder: x4 quadrature decoding from a transition table ---------- */
static const int8_t QDEC[16] = {0, -1, 1, 0, 1, 0, 0, -1, -1, 0, 0, 1, 0, 1, -1, 0};

static inline void enc_update(void) {
    uint8_t ab = (PIND >> 2) & 0x03; /* D2 = A, D3 = B */
    enc_state = ((enc_state << 2) | ab) & 0x0F;
    enc_count += QDEC[enc_state];
}
ISR(INT0_vect) { enc_update(); }
ISR(INT1_vect) { enc_update(); }

/* ---- Timer1: the sample clock ------------------------------------------ */
static void timer_start(uint32_t period_us) {
    /* prescaler 64: 4 us per count at 16 MHz; 35 ms = 8750 counts */
    uint32_t top = (period_us / 4UL) - 1UL;
    if (top > 65535UL) top = 65535UL;
    TCCR1A = 0;
    TCCR1B = (1 << WGM12) | (1 << CS11) | (1 << CS10);
    OCR1A = (uint16_t)top;
    TCNT1 = 0;
    TIMSK1 = (1 << OCIE1A);
}
static void timer_stop(void) { TIMSK1 = 0; TCCR1B = 0; }
ISR(TIMER1_COMPA_vect) { tick = 1; }

/* ---- UART ----------------------------------------------------------------- */
static void uart_init(void) {
    uint16_t ubrr = (uint16_t)((F_CPU / (8UL * IRR_BAUD)) - 1UL); /* double speed */
    UCSR0A = (1 << U2X0);
    UBRR0H = (uint8_t)(ubrr >> 8);
    UBRR0L = (uint8_t)ubrr;
    UCSR0B = (1 << RXEN0) | (1 << TXEN0);
    UCSR0C = (1 << UCSZ01) | (1 << UCSZ00);
}
static void uart_putc(char c) {
    while (!(UCSR0A & (1 << UDRE0))) {
    }
    UDR0 = c;
}
static void uart_puts(const char *s) {
    while (*s) uart_putc(*s++);
}
static int uart_getc_nb(void) {
    if (UCSR0A & (1 << RXC0)) return UDR0;
    return -1;
}

/* ---- I2C and the MCP4725 ------------------------------------------------- */
static void twi_init(void) {
    TWSR = 0;
    TWBR = (uint8_t)(((F_CPU / 400000UL) - 16UL) / 2UL); /* 400 kHz */
}
static uint8_t twi_wait(void) {
    uint16_t n = 0;
    while (!(TWCR & (1 << TWINT))) {
        if (++n == 0) return 0; /* bus stuck: give up, the watchdog covers it */
    }
    return 1;
}
static void dac_write(uint16_t code) {
    if (code > DAC_MAX) code = DAC_MAX;
    TWCR = (1 << TWINT) | (1 << TWSTA) | (1 << TWEN);
    if (!twi_wait()) return;
    TWDR = (DAC_ADDR << 1) | TW_WRITE;
    TWCR = (1 << TWINT) | (1 << TWEN);
    if (!twi_wait()) return;
    TWDR = (uint8_t)((code >> 8) & 0x0F); /* fast mode write, no power down */
    TWCR = (1 << TWINT) | (1 << TWEN);
    if (!twi_wait()) return;
    TWDR = (uint8_t)(code & 0xFF);
    TWCR = (1 << TWINT) | (1 << TWEN);
    if (!twi_wait()) return;
    TWCR = (1 << TWINT) | (1 << TWSTO) | (1 << TWEN);
}

/* ---- commands ---------------------------------------------------------------- */
static char line[IRR_MAX_LINE + 1];
static uint8_t len = 0;

static void reply_error(uint8_t code) {
    char out[16];
    snprintf(out, sizeof out, "E %u\n", code);
    uart_puts(out);
}

static void handle(char *s) {
    char out[IRR_MAX_LINE + 1];
    char *arg1 = strchr(s, ' ');
    char *arg2 = NULL;
    if (arg1) {
        *arg1++ = 0;
        arg2 = strchr(arg1, ' ');
        if (arg2) *arg2++ = 0;
    }
    if (!strcmp(s, "HELLO")) {
        snprintf(out, sizeof out, "IRR %u %ld %lu 1000 %u %u\n", IRR_PROTOCOL_VERSION,
                 COUNTS_PER_REV, DEFAULT_DT_US, DAC_ZERO, DAC_MAX);
        uart_puts(out);
    } else if (!strcmp(s, "START") && arg1) {
        uint32_t d = strtoul(arg1, NULL, 10);
        if (d < IRR_DT_US_MIN || d > IRR_DT_US_MAX) { reply_error(IRR_E_BAD_FIELD); return; }
        dt_us = d;
        seq = 0;
        late = 0;
        last_reply = -1;
        running = 1;
        uart_puts("OK\n");
        timer_start(dt_us);
        tick = 1; /* first sample now */
    } else if (!strcmp(s, "D") && arg1 && arg2) {
        int32_t k = atol(arg1);
        long code = atol(arg2);
        if (code < 0 || code > DAC_MAX) { reply_error(IRR_E_BAD_FIELD); return; }
        if (!running) { reply_error(IRR_E_NOT_STARTED); return; }
        if (k < (int32_t)seq - 1) late++;
        dac_write((uint16_t)code);
        last_reply = k;
    } else if (!strcmp(s, "ZERO")) {
        cli();
        enc_count = 0;
        sei();
        uart_puts("OK\n");
    } else if (!strcmp(s, "PING") && arg1) {
        snprintf(out, sizeof out, "PONG %s\n", arg1);
        uart_puts(out);
    } else if (!strcmp(s, "STOP")) {
        running = 0;
        timer_stop();
        dac_write(DAC_ZERO);
        uart_puts("STOPPED\n");
    } else {
        reply_error(IRR_E_UNKNOWN_COMMAND);
    }
}

static void sample(void) {
    char out[IRR_MAX_LINE + 1];
    int32_t c;
    if (seq > 0 && (int32_t)(seq - 1) - last_reply >= IRR_WATCHDOG_SAMPLES) {
        running = 0;
        timer_stop();
        dac_write(DAC_ZERO);
        snprintf(out, sizeof out, "W %lu\n", (unsigned long)seq);
        uart_puts(out);
        return;
    }
    cli();
    c = enc_count;
    sei();
    snprintf(out, sizeof out, "S %lu %lu %ld %lu\n", (unsigned long)seq,
             (unsigned long)(seq * dt_us), (long)c, (unsigned long)late);
    uart_puts(out);
    seq++;
}

int main(void) {
    DDRD &= ~((1 << PD2) | (1 << PD3));
    PORTD |= (1 << PD2) | (1 << PD3); /* pull-ups for open-collector encoders */
    EICRA = (1 << ISC00) | (1 << ISC10); /* any edge */
    EIMSK = (1 << INT0) | (1 << INT1);
    uart_init();
    twi_init();
    dac_write(DAC_ZERO);
    /* the decoder's history starts from the lines as they are (both high at rest with
       the pull-ups), not from 00: else the first edges are decoded backwards */
    enc_state = (PIND >> 2) & 0x03;
    EIFR = (1 << INTF0) | (1 << INTF1); /* edges of the pull-ups' rise are not motion */
    sei();
    for (;;) {
        int ch = uart_getc_nb();
        if (ch >= 0) {
            if (ch == '\n') {
                line[len] = 0;
                if (len) handle(line);
                len = 0;
            } else if (ch != '\r') {
                if (len < IRR_MAX_LINE) line[len++] = (char)ch;
                else len = 0; /* too long: drop */
            }
        }
        if (running && tick) {
            tick = 0;
            sample();
        }
    }
}
