/* STM32F411CEU6 (black pill) memory map: 512 KiB flash at 0x08000000, 128 KiB SRAM at 0x20000000. The stack is
 * reserved at the top of RAM (.stack, FW_STACK_SIZE bytes): the link fails if data, bss and
 * stack do not fit together. The semihosting test images (newlib) also read __bss_start__,
 * __bss_end__ and __end__ (the start of newlib's heap). */
FW_STACK_SIZE = 4096;
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 512K
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}

ENTRY(Reset_Handler)
__stack_top__ = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text : {
        *(.text*)
        KEEP(*(.init)) KEEP(*(.fini))
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH
    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
    .ARM.exidx : {
        __exidx_start = .;
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
        __exidx_end = .;
    } > FLASH
    .preinit_array : {
        PROVIDE_HIDDEN(__preinit_array_start = .);
        KEEP(*(.preinit_array*))
        PROVIDE_HIDDEN(__preinit_array_end = .);
    } > FLASH
    .init_array : {
        PROVIDE_HIDDEN(__init_array_start = .);
        KEEP(*(SORT(.init_array.*))) KEEP(*(.init_array*))
        PROVIDE_HIDDEN(__init_array_end = .);
    } > FLASH
    .fini_array : {
        PROVIDE_HIDDEN(__fini_array_start = .);
        KEEP(*(SORT(.fini_array.*))) KEEP(*(.fini_array*))
        PROVIDE_HIDDEN(__fini_array_end = .);
    } > FLASH
    . = ALIGN(4);
    __data_load__ = .;
    .data : AT(__data_load__) {
        __data_start__ = .;
        *(.data*)
        . = ALIGN(4);
        __data_end__ = .;
    } > RAM
    .bss (NOLOAD) : {
        __bss_start__ = .;
        *(.bss*) *(COMMON)
        . = ALIGN(8);
        __bss_end__ = .;
    } > RAM
    __end__ = .;
    end = .;
    .stack ORIGIN(RAM) + LENGTH(RAM) - FW_STACK_SIZE (NOLOAD) : {
        . += FW_STACK_SIZE;
    } > RAM
    ASSERT(__bss_end__ <= ORIGIN(RAM) + LENGTH(RAM) - FW_STACK_SIZE,
           "data + bss + stack do not fit the RAM")
}
