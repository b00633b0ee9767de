/* Runs a sketch on a host: Serial serves stdin as fast as the sketch reads it, each loop()
 * call is 1 ms of simulated time, then 2 s of idle loops follow EOF (so the sketch's own
 * failsafe can show). Servo commands
 * are printed as "t_ms pin us". */
#include <stdio.h>

#include "Arduino.h"
#include "Servo.h"

static unsigned long now_ms = 0;
static int pending = -2;  // -2: nothing read yet, -1: EOF
HostSerial Serial;

unsigned long millis() { return now_ms; }
void HostSerial::begin(unsigned long) {}
int HostSerial::available() {
  if (pending == -2) pending = getchar();
  return pending >= 0 ? 1 : 0;
}
int HostSerial::read() {
  if (!available()) return -1;
  int c = pending;
  pending = -2;
  return c;
}

uint8_t Servo::attach(int pin) {
  pin_ = pin;
  return 1;
}
void Servo::writeMicroseconds(int us) { printf("%lu %d %d\n", now_ms, pin_, us); }

int main() {
  setup();
  while (Serial.available()) {
    loop();
    now_ms++;
  }
  for (int i = 0; i < 2000; i++) {
    loop();
    now_ms++;
  }
  return 0;
}
