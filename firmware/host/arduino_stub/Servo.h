/* Host stand-in for the Arduino Servo library: prints each command. */
#ifndef FACEAR_HOST_SERVO_H
#define FACEAR_HOST_SERVO_H
#include <stdint.h>

class Servo {
 public:
  uint8_t attach(int pin);
  void writeMicroseconds(int us);

 private:
  int pin_ = -1;
};
#endif
