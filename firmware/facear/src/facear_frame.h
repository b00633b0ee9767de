/* Decoder for the FaceAR serial frame (docs/serial-protocol.md). C99, no allocation, one
 * byte at a time: suitable for an AVR, an RP2040 or an ESP32 as well as a host program.
 *
 *   offset  size  field
 *   0       2     sync FA CE
 *   2       1     version (1)
 *   3       1     sequence number (wraps at 255)
 *   4       1     flags: bit 0 face tracked, bit 1 calibrating, bit 2 failsafe
 *   5       1     channel count N (0..32)
 *   6       2N    N pulses in microseconds, big-endian uint16 (0 = channel not driven)
 *   6+2N    2     CRC-16/CCITT-FALSE of bytes 2 .. 5+2N, big-endian
 *
 * Corrupt input (bad CRC, an unknown version, a truncated frame, garbage between frames) is
 * dropped and the decoder resynchronises on the next sync pair, rescanning the bytes it had
 * buffered so that a frame starting inside a rejected one is still found. */
#ifndef FACEAR_FRAME_H
#define FACEAR_FRAME_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FACEAR_SYNC0 0xFAu
#define FACEAR_SYNC1 0xCEu
#define FACEAR_VERSION 1u
#define FACEAR_MAX_CHANNELS 32u
#define FACEAR_HEADER_SIZE 6u
#define FACEAR_MAX_FRAME (FACEAR_HEADER_SIZE + 2u * FACEAR_MAX_CHANNELS + 2u)

#define FACEAR_FLAG_FACE 0x01u
#define FACEAR_FLAG_CALIBRATING 0x02u
#define FACEAR_FLAG_FAILSAFE 0x04u

typedef struct {
    uint8_t seq;
    uint8_t flags;
    uint8_t count;
    uint16_t pulse_us[FACEAR_MAX_CHANNELS]; /* 0 = not driven */
} facear_frame_t;

typedef struct {
    uint8_t buf[FACEAR_MAX_FRAME];
    uint8_t len;
    uint32_t frames;        /* frames accepted */
    uint32_t crc_errors;    /* complete frames whose CRC did not match */
    uint32_t header_errors; /* sync found but version or count impossible */
    uint32_t skipped;       /* bytes discarded while looking for sync */
} facear_decoder_t;

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection; "123456789" -> 0x29B1. */
uint16_t facear_crc16(const uint8_t *data, size_t len);

void facear_decoder_init(facear_decoder_t *d);

/* Feed one received byte. Returns 1 and fills *out when a valid frame completed, else 0.
 * Call facear_decoder_next() until it returns 0 to drain frames still buffered. */
int facear_decoder_feed(facear_decoder_t *d, uint8_t byte, facear_frame_t *out);

/* Look for a complete frame in the bytes already buffered (1 = *out filled). */
int facear_decoder_next(facear_decoder_t *d, facear_frame_t *out);

#ifdef __cplusplus
}
#endif

#endif /* FACEAR_FRAME_H */
