/* Just enough of the Arduino API to build and run examples/arduino sketches on a host, for
 * the tests: Serial reads stdin, millis() is a simulated clock advanced by the runner. */
#ifndef FACEAR_HOST_ARDUINO_H
#define FACEAR_HOST_ARDUINO_H
#include <stdint.h>

unsigned long millis();

class HostSerial {
 public:
  void begin(unsigned long baud);
  int available();
  int read();
};
extern HostSerial Serial;

void setup();
void loop();
#endif
