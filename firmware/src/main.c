/*
 * main.c - rtcldl motor controller for the Arduino Nano (ATmega328P, 16 MHz), plain avr-libc.
 *
 * Pins: D9 (PB1) left servo, D10 (PB2) right servo, A0..A7 light sensors, UART0 to the host.
 * The protocol logic is device.c; this file is the hardware around it:
 *
 * - Servos: Timer1 runs free (normal mode, clk/8 = 0.5 us per tick). Each servo has its own
 *   compare channel (A: D9, B: D10); the compare interrupt sets or clears the pin and moves
 *   OCR1x on by the pulse width or by the rest of the 20 ms frame. The width is latched at the
 *   rising edge, so a pulse is never cut short by a new command. The two channels are 10 ms
 *   apart, so their edges never meet. Hardware PWM (mode 14) is avoided on purpose: simavr 1.6
 *   emulates it wrongly (shared/notes/simavr.md), and a software edge in a compare interrupt
 *   is within a few us on the real part (the other interrupts are a few dozen cycles long).
 * - Time: the main loop accumulates TCNT1, so no timer interrupt is spent on a clock.
 * - ADC: Timer0 ticks every 248 us and its interrupt takes the last conversion and starts the
 *   next, A0..A7 in turn (each input every 1.98 ms); the last 16 samples of each are kept.
 * - UART: 115200 8N1 (U2X, UBRR 16), receive and transmit through interrupt-driven rings.
 * - Watchdog: 250 ms; it is fed only while the servo interrupts are alive.
 * - The CPU sleeps (idle) when there is nothing to do; every interrupt wakes it.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "device.h"

#define TICKS_PER_US 2u
#define FRAME_TICKS 40000u   /* 20 ms */

/* ---- reset cause, read before anything can clear it ---- */
static uint8_t reset_cause __attribute__((section(".noinit")));

void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable(); /* a watchdog reset leaves the watchdog running at its shortest period */
}

/* ---- servos ---- */
static volatile uint16_t servo_target[2] = {DEV_STOP_US * TICKS_PER_US, DEV_STOP_US * TICKS_PER_US};
static uint16_t servo_width[2];
static uint8_t servo_high[2];
static volatile uint8_t servo_beats;

ISR(TIMER1_COMPA_vect)
{
    if (servo_high[0]) {
        PORTB &= (uint8_t)~_BV(PB1);
        OCR1A += FRAME_TICKS - servo_width[0];
        servo_high[0] = 0;
    } else {
        PORTB |= _BV(PB1);
        servo_width[0] = servo_target[0];
        OCR1A += servo_width[0];
        servo_high[0] = 1;
        servo_beats++;
    }
}

ISR(TIMER1_COMPB_vect)
{
    if (servo_high[1]) {
        PORTB &= (uint8_t)~_BV(PB2);
        OCR1B += FRAME_TICKS - servo_width[1];
        servo_high[1] = 0;
    } else {
        PORTB |= _BV(PB2);
        servo_width[1] = servo_target[1];
        OCR1B += servo_width[1];
        servo_high[1] = 1;
    }
}

static void servo_init(void)
{
    PORTB &= (uint8_t)~(_BV(PB1) | _BV(PB2));
    DDRB |= _BV(PB1) | _BV(PB2);
    TCCR1A = 0;            /* normal mode, compare outputs disconnected (the ISRs drive the pins) */
    TCNT1 = 0;
    OCR1A = 2000;          /* first left pulse after 1 ms, the right one 10 ms later */
    OCR1B = 2000 + FRAME_TICKS / 2;
    TIFR1 = _BV(OCF1A) | _BV(OCF1B);
    TIMSK1 = _BV(OCIE1A) | _BV(OCIE1B);
    TCCR1B = _BV(CS11);    /* clk/8 */
}

/* ---- ADC, paced by Timer0 ---- */
/* Timer0 (CTC, clk/64) ticks every 248 us and starts one conversion per tick; the
 * conversion (13 ADC clocks at clk/128 = 104 us) is done long before the next tick reads it.
 * One interrupt per sample, and none from the ADC itself. */
#define ADC_TICK_OCR 61        /* 62 counts of 4 us = 248 us: A0..A7 every 1.98 ms */
static volatile uint16_t adc_samples[DEV_MAX_SENSORS][DEV_MAX_AVERAGE];
static volatile uint8_t adc_head[DEV_MAX_SENSORS];   /* next slot to write */
static volatile uint8_t adc_count[DEV_MAX_SENSORS];  /* samples held, up to 16 */
static uint8_t adc_channel;
static volatile uint8_t adc_ticks;                   /* wakes the main loop's periodic work */

ISR(TIMER0_COMPA_vect, ISR_NOBLOCK)  /* the servo edges may interrupt this one */
{
    adc_ticks++;
    if (ADCSRA & _BV(ADSC))
        return;                      /* cannot happen at these rates; never read a busy ADC */
    uint16_t v = ADC;
    uint8_t ch = adc_channel;
    uint8_t h = adc_head[ch];
    adc_samples[ch][h] = v;
    adc_head[ch] = (uint8_t)((h + 1) & (DEV_MAX_AVERAGE - 1));
    if (adc_count[ch] < DEV_MAX_AVERAGE)
        adc_count[ch]++;
    ch = (uint8_t)((ch + 1) & 7);
    adc_channel = ch;
    ADMUX = (uint8_t)(_BV(REFS0) | ch);
    ADCSRA |= _BV(ADSC);
}

static void adc_init(void)
{
    DIDR0 = 0x3F;                                   /* A0..A5 digital inputs off (A6, A7 have none) */
    adc_channel = 0;
    ADMUX = _BV(REFS0);                             /* AVcc reference, A0 */
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    ADCSRA |= _BV(ADSC);
    TCCR0A = _BV(WGM01);                            /* CTC */
    OCR0A = ADC_TICK_OCR;
    TIMSK0 = _BV(OCIE0A);
    TCCR0B = _BV(CS01) | _BV(CS00);                 /* clk/64: 4 us */
}

static uint16_t sensor_mean(void *ctx, uint8_t ch, uint8_t average)
{
    (void)ctx;
    uint8_t count, head;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        count = adc_count[ch];
        head = adc_head[ch];
    }
    if (average > count)
        average = count;
    if (average == 0)
        return 0;
    uint16_t sum = 0;
    for (uint8_t k = 0; k < average; k++) {
        uint8_t i = (uint8_t)((head - 1 - k) & (DEV_MAX_AVERAGE - 1));
        uint16_t v;
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = adc_samples[ch][i]; }
        sum += v;
    }
    return (uint16_t)((sum + average / 2) / average);
}

/* ---- UART ---- */
#define RX_RING 64   /* powers of two */
#define TX_RING 128
static volatile uint8_t rx_ring[RX_RING];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t tx_ring[TX_RING];
static volatile uint8_t tx_head, tx_tail;

ISR(USART_RX_vect)
{
    uint8_t b = UDR0;
    uint8_t h = rx_head, n = (uint8_t)((h + 1) & (RX_RING - 1));
    if (n != rx_tail) {     /* full: the byte is lost and the frame fails its CRC */
        rx_ring[h] = b;
        rx_head = n;
    }
}

ISR(USART_UDRE_vect)
{
    uint8_t t = tx_tail;
    if (t == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_ring[t];
    tx_tail = (uint8_t)((t + 1) & (TX_RING - 1));
}

static uint8_t uart_send(void *ctx, const uint8_t *frame, uint8_t len)
{
    (void)ctx;
    uint8_t h = tx_head;
    uint8_t used = (uint8_t)((h - tx_tail) & (TX_RING - 1));
    if (len > TX_RING - 1 - used)
        return 0;
    for (uint8_t i = 0; i < len; i++) {
        tx_ring[h] = frame[i];
        h = (uint8_t)((h + 1) & (TX_RING - 1));
    }
    tx_head = h;
    UCSR0B |= _BV(UDRIE0);
    return 1;
}

static void uart_init(void)
{
    UCSR0A = _BV(U2X0);              /* before UBRR0: simavr 1.6 takes U2X0 at the UBRR0 write */
    UBRR0H = 0;
    UBRR0L = 16;                     /* 115200 baud with U2X: +2.1 % */
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

/* ---- clock from Timer1 ---- */
static uint16_t clock_last;
static uint32_t clock_ticks_us;   /* sub-millisecond remainder, in timer ticks */
static uint32_t clock_ms;

static uint32_t clock_now_ms(void)
{
    uint16_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = TCNT1; }
    clock_ticks_us += (uint16_t)(t - clock_last);  /* the loop runs far more often than every 32 ms */
    clock_last = t;
    while (clock_ticks_us >= 1000u * TICKS_PER_US) {
        clock_ticks_us -= 1000u * TICKS_PER_US;
        clock_ms++;
    }
    return clock_ms;
}

static device dev;

int main(void)
{
    uint8_t wdt = (reset_cause & _BV(WDRF)) ? 1 : 0;
    servo_init();
    adc_init();
    uart_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    wdt_enable(WDTO_250MS);
    sei();
    device_init(&dev, uart_send, sensor_mean, 0, wdt, clock_now_ms());

    uint8_t beats_seen = servo_beats;
    uint32_t beat_ms = clock_ms;
    uint8_t done_tick = adc_ticks;
    for (;;) {
        /* most wake-ups are the ADC tick's (every 248 us): the protocol work runs when a byte
         * came in or about 1 ms has passed, which keeps the CPU (and the emulator) mostly asleep */
        uint8_t t = adc_ticks;
        if (rx_tail != rx_head || (uint8_t)(t - done_tick) >= 4) {
            done_tick = t;
            uint32_t now = clock_now_ms();
            while (rx_tail != rx_head) {
                uint8_t t = rx_tail;
                uint8_t b = rx_ring[t];
                rx_tail = (uint8_t)((t + 1) & (RX_RING - 1));
                device_rx_byte(&dev, b, now);
            }
            device_poll(&dev, now);
            uint16_t l = (uint16_t)(device_pulse_us(&dev, 0) * TICKS_PER_US);
            uint16_t r = (uint16_t)(device_pulse_us(&dev, 1) * TICKS_PER_US);
            ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
                servo_target[0] = l;
                servo_target[1] = r;
            }
            /* feed the watchdog only while the servo interrupt keeps beating (every 20 ms) */
            if (servo_beats != beats_seen) {
                beats_seen = servo_beats;
                beat_ms = now;
            }
            if ((uint32_t)(now - beat_ms) < 100)
                wdt_reset();
#ifdef FW_TEST_HANG
            /* test build only (make hangtest): the main loop hangs at the first STOP, with the
             * interrupts still running, so that the tests see the watchdog reset the firmware */
            if (dev.host_stop)
                for (;;) {}
#endif
        }

        cli();
        if (rx_tail == rx_head) {
            sleep_enable();
            sei();          /* the instruction after SEI runs first: no wake-up is missed */
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
