// sparsemocap line protocol v1 (docs/sensors.md) for an MPU-6050 on I2C.
//
// Wiring (Arduino Uno/Nano): VCC -> 5V (GY-521 boards have a regulator) or 3V3,
// GND -> GND, SDA -> A4, SCL -> A5, AD0 -> GND (I2C address 0x68).
// Output: 115200 baud, 100 lines per second:
//   $SMH,1,mpu6050,<accel ±g>,<gyro ±deg/s>,<rate Hz>*HH   at start and every 100 lines
//   $SMD,<seq>,<micros>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>*HH   raw counts, int16
// HH = XOR of the bytes between '$' and '*', two hex digits.
//
// Register facts: InvenSense "MPU-6000 and MPU-6050 Register Map and
// Descriptions" RM-MPU-6000A-00 rev 4.2: SMPLRT_DIV 0x19, CONFIG 0x1A
// (DLPF_CFG bits 2:0), GYRO_CONFIG 0x1B and ACCEL_CONFIG 0x1C (full-scale
// select in bits 4:3), ACCEL_XOUT_H 0x3B .. GYRO_ZOUT_L 0x48 (big-endian,
// temperature at 0x41-0x42 in between), PWR_MGMT_1 0x6B, WHO_AM_I 0x75 (0x68).
// Sample rate = 1 kHz / (1 + SMPLRT_DIV) when the DLPF is on.

#include <Wire.h>

static const uint8_t MPU_ADDR = 0x68;
static const uint8_t REG_SMPLRT_DIV = 0x19;
static const uint8_t REG_CONFIG = 0x1A;
static const uint8_t REG_GYRO_CONFIG = 0x1B;
static const uint8_t REG_ACCEL_CONFIG = 0x1C;
static const uint8_t REG_ACCEL_XOUT_H = 0x3B;
static const uint8_t REG_PWR_MGMT_1 = 0x6B;
static const uint8_t REG_WHO_AM_I = 0x75;

// Full-scale selections: index 0..3 = ±2/4/8/16 g and ±250/500/1000/2000 deg/s.
static const uint8_t ACCEL_FS_SEL = 3;  // ±16 g: wrist and ankle impacts exceed ±8 g
static const uint8_t GYRO_FS_SEL = 3;   // ±2000 deg/s
static const int ACCEL_FS_G[4] = {2, 4, 8, 16};
static const int GYRO_FS_DPS[4] = {250, 500, 1000, 2000};
static const uint16_t RATE_HZ = 100;
static const uint32_t PERIOD_US = 1000000UL / RATE_HZ;
static const uint16_t HEADER_EVERY = 100;

static uint16_t seq = 0;
static uint32_t next_us = 0;
static char line[96];

static void writeRegister(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(MPU_ADDR);
  Wire.write(reg);
  Wire.write(value);
  Wire.endTransmission();
}

static uint8_t readRegister(uint8_t reg) {
  Wire.beginTransmission(MPU_ADDR);
  Wire.write(reg);
  Wire.endTransmission(false);
  Wire.requestFrom(MPU_ADDR, (uint8_t)1);
  return Wire.available() ? Wire.read() : 0xFF;
}

// Sends "$<body>*HH\r\n".
static void sendSentence(const char *body) {
  uint8_t cs = 0;
  for (const char *p = body; *p; ++p) cs ^= (uint8_t)*p;
  Serial.print('$');
  Serial.print(body);
  Serial.print('*');
  if (cs < 0x10) Serial.print('0');
  Serial.print(cs, HEX);
  Serial.print("\r\n");
}

static void sendHeader() {
  snprintf(line, sizeof line, "SMH,1,mpu6050,%d,%d,%u", ACCEL_FS_G[ACCEL_FS_SEL], GYRO_FS_DPS[GYRO_FS_SEL],
           RATE_HZ);
  sendSentence(line);
}

void setup() {
  Serial.begin(115200);
  Wire.begin();
  Wire.setClock(400000);              // fast mode: a 14-byte burst takes ~0.4 ms
  writeRegister(REG_PWR_MGMT_1, 0x01);  // wake up, clock from the X gyro PLL
  delay(100);
  writeRegister(REG_CONFIG, 0x03);      // DLPF 44 Hz accel / 42 Hz gyro, 1 kHz internal rate
  writeRegister(REG_SMPLRT_DIV, (uint8_t)(1000 / RATE_HZ - 1));
  writeRegister(REG_GYRO_CONFIG, GYRO_FS_SEL << 3);
  writeRegister(REG_ACCEL_CONFIG, ACCEL_FS_SEL << 3);
  if (readRegister(REG_WHO_AM_I) != 0x68) {
    sendSentence("SME,no MPU-6050 at 0x68");  // not a data sentence: the host ignores it
  }
  sendHeader();
  next_us = micros();
}

void loop() {
  if ((int32_t)(micros() - next_us) < 0) return;
  next_us += PERIOD_US;
  uint32_t t = micros();

  Wire.beginTransmission(MPU_ADDR);
  Wire.write(REG_ACCEL_XOUT_H);
  Wire.endTransmission(false);
  if (Wire.requestFrom(MPU_ADDR, (uint8_t)14) != 14) return;  // bus error: the host sees a seq gap
  int16_t v[7];
  for (int i = 0; i < 7; ++i) {
    uint8_t hi = Wire.read();
    uint8_t lo = Wire.read();
    v[i] = (int16_t)((hi << 8) | lo);
  }
  // v[3] is the temperature; not sent
  snprintf(line, sizeof line, "SMD,%u,%lu,%d,%d,%d,%d,%d,%d", seq, (unsigned long)t, v[0], v[1], v[2], v[4], v[5],
           v[6]);
  sendSentence(line);
  ++seq;
  if (seq % HEADER_EVERY == 0) sendHeader();
}
