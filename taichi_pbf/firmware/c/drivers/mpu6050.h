/* MPU-6050 accelerometer over I2C (address 0x68, AD0 low). */
#ifndef FW_MPU6050_H
#define FW_MPU6050_H

#include <stdint.h>

#define MPU_ADDR 0x68u
#define MPU_REG_CONFIG 0x1Au       /* DLPF_CFG in bits 0-2 */
#define MPU_REG_ACCEL_CONFIG 0x1Cu /* AFS_SEL in bits 3-4: 0 = +-2 g */
#define MPU_REG_ACCEL_XOUT_H 0x3Bu /* X, Y, Z: 6 bytes, big-endian */
#define MPU_REG_PWR_MGMT_1 0x6Bu   /* 0x01: awake, clocked from the X gyro's PLL */
#define MPU_REG_WHO_AM_I 0x75u     /* reads 0x68 */
#define MPU_WHO_AM_I 0x68u
#define MPU_LSB_PER_G 16384.0f     /* at +-2 g */

/* An I2C error (i2c.h: I2C_NACK, I2C_TIMEOUT, I2C_BUS_ERROR), or: */
#define MPU_ERR_ID (-10) /* WHO_AM_I answered something else */

/* WHO_AM_I, wake, +-2 g, the digital low-pass filter `dlpf` (0-6); 0 or the error. */
int mpu6050_init(uint8_t dlpf);

/* One burst read of the acceleration in g along the IMU's own X, Y, Z; 0 or the error. */
int mpu6050_read_g(float *ax, float *ay, float *az);

#endif
