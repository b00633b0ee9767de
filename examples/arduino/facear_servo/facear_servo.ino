// FaceAR servo receiver for Arduino-compatible boards (Uno, Nano, Mega, RP2040, ESP32 with
// an Arduino Servo library). It reads FaceAR frames (docs/serial-protocol.md) from the USB
// serial port and drives up to NUM_SERVOS hobby servos with the pulses they carry.
//
// Install the decoder first: copy (or symlink) firmware/facear into your Arduino libraries
// folder (e.g. ~/Arduino/libraries/FaceAR), or zip it and use Sketch > Include Library >
// Add .ZIP Library. Then on the device: [serial] protocol = "facear", baudrate = 115200.
//
// Safety on this side too: if no valid frame arrives for FAILSAFE_MS (cable pulled, host
// crashed), every servo is driven to its NEUTRAL_US pulse.

#include <Arduino.h>
#include <Servo.h>
#include <facear_frame.h>

const uint8_t NUM_SERVOS = 6;
const uint8_t SERVO_PINS[NUM_SERVOS] = {3, 5, 6, 9, 10, 11};
const uint16_t NEUTRAL_US[NUM_SERVOS] = {1000, 1000, 1000, 1000, 1000, 1500};
const uint16_t MIN_US = 500, MAX_US = 2500;  // never command a pulse outside this
const unsigned long FAILSAFE_MS = 500;

Servo servos[NUM_SERVOS];
facear_decoder_t decoder;
facear_frame_t frame;
unsigned long last_frame_ms = 0;
bool in_failsafe = true;

static void drive(uint8_t i, uint16_t us) {
  if (us < MIN_US) us = MIN_US;
  if (us > MAX_US) us = MAX_US;
  servos[i].writeMicroseconds(us);
}

static void neutral() {
  for (uint8_t i = 0; i < NUM_SERVOS; i++) drive(i, NEUTRAL_US[i]);
}

static void apply(const facear_frame_t &f) {
  for (uint8_t i = 0; i < f.count && i < NUM_SERVOS; i++) {
    if (f.pulse_us[i] != 0) drive(i, f.pulse_us[i]);  // 0 = channel not driven
  }
}

void setup() {
  Serial.begin(115200);
  for (uint8_t i = 0; i < NUM_SERVOS; i++) servos[i].attach(SERVO_PINS[i]);
  neutral();
  facear_decoder_init(&decoder);
  last_frame_ms = millis();
}

void loop() {
  while (Serial.available() > 0) {
    int got = facear_decoder_feed(&decoder, (uint8_t)Serial.read(), &frame);
    while (got) {
      apply(frame);
      last_frame_ms = millis();
      in_failsafe = false;
      got = facear_decoder_next(&decoder, &frame);
    }
  }
  if (!in_failsafe && millis() - last_frame_ms > FAILSAFE_MS) {
    neutral();
    in_failsafe = true;
  }
}
