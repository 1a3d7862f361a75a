#include "mpu6050.h"

#include "i2c.h"

int mpu6050_init(uint8_t dlpf)
{
    uint8_t id = 0;
    int err = i2c_read_regs(MPU_ADDR, MPU_REG_WHO_AM_I, &id, 1);
    if (err)
        return err;
    if (id != MPU_WHO_AM_I)
        return MPU_ERR_ID;
    if ((err = i2c_write_reg(MPU_ADDR, MPU_REG_PWR_MGMT_1, 0x01u)))
        return err;
    if ((err = i2c_write_reg(MPU_ADDR, MPU_REG_ACCEL_CONFIG, 0x00u)))
        return err;
    return i2c_write_reg(MPU_ADDR, MPU_REG_CONFIG, (uint8_t)(dlpf & 7u));
}

static float axis(const uint8_t *b)
{
    int16_t v = (int16_t)(uint16_t)(((uint16_t)b[0] << 8) | b[1]);
    return (float)v * (1.0f / MPU_LSB_PER_G);
}

int mpu6050_read_g(float *ax, float *ay, float *az)
{
    uint8_t b[6];
    int err = i2c_read_regs(MPU_ADDR, MPU_REG_ACCEL_XOUT_H, b, 6);
    if (err)
        return err;
    *ax = axis(b);
    *ay = axis(b + 2);
    *az = axis(b + 4);
    return 0;
}
