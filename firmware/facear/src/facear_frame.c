/* FaceAR serial frame decoder: see facear_frame.h and docs/serial-protocol.md. */
#include "facear_frame.h"

#include <string.h>

uint16_t facear_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    int bit;
    for (i = 0; i < len; i++) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (bit = 0; bit < 8; bit++) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

void facear_decoder_init(facear_decoder_t *d)
{
    memset(d, 0, sizeof *d);
}

/* Drop the first n buffered bytes. */
static void drop(facear_decoder_t *d, uint8_t n)
{
    if (n >= d->len) {
        d->len = 0;
        return;
    }
    memmove(d->buf, d->buf + n, (size_t)(d->len - n));
    d->len = (uint8_t)(d->len - n);
}

int facear_decoder_next(facear_decoder_t *d, facear_frame_t *out)
{
    for (;;) {
        uint8_t count, i;
        size_t size;
        uint16_t crc;
        if (d->len == 0) {
            return 0;
        }
        if (d->buf[0] != FACEAR_SYNC0 || (d->len > 1 && d->buf[1] != FACEAR_SYNC1)) {
            d->skipped++;
            drop(d, 1);
            continue;
        }
        if (d->len < FACEAR_HEADER_SIZE) {
            return 0; /* wait for the header */
        }
        count = d->buf[5];
        if (d->buf[2] != FACEAR_VERSION || count > FACEAR_MAX_CHANNELS) {
            d->header_errors++;
            drop(d, 1);
            continue;
        }
        size = FACEAR_HEADER_SIZE + 2u * count + 2u;
        if (d->len < size) {
            return 0; /* wait for the rest */
        }
        crc = (uint16_t)((uint16_t)d->buf[size - 2] << 8 | d->buf[size - 1]);
        if (facear_crc16(d->buf + 2, size - 4) != crc) {
            d->crc_errors++;
            drop(d, 1); /* a frame may begin inside this one: rescan from the next byte */
            continue;
        }
        out->seq = d->buf[3];
        out->flags = d->buf[4];
        out->count = count;
        for (i = 0; i < count; i++) {
            out->pulse_us[i] = (uint16_t)((uint16_t)d->buf[6 + 2 * i] << 8 | d->buf[7 + 2 * i]);
        }
        d->frames++;
        drop(d, (uint8_t)size);
        return 1;
    }
}

int facear_decoder_feed(facear_decoder_t *d, uint8_t byte, facear_frame_t *out)
{
    if (d->len == sizeof d->buf) {
        /* cannot happen with a valid header (a frame fits the buffer); be safe anyway */
        d->skipped++;
        drop(d, 1);
    }
    d->buf[d->len++] = byte;
    return facear_decoder_next(d, out);
}
