/*
 * Linker script for QEMU "mps2-an500" (Arm MPS2 + AN500, Cortex-M7).
 *
 * Memory map as modelled by QEMU (hw/arm/mps2.c; check with the monitor
 * command "info mtree"):
 *   0x00000000 .. 0x003fffff  ZBT SSRAM1 (4 MiB)    code, vectors, rodata
 *   0x20000000 .. 0x203fffff  ZBT SSRAM2/3 (4 MiB)  data, bss, heap, stack
 *   0x60000000 .. 0x60ffffff  PSRAM (16 MiB)        unused
 * Both SSRAMs are RAM in QEMU; -kernel loads segments at their load
 * (physical) address, and Reset_Handler copies .data to its run address.
 */
ENTRY(Reset_Handler)

MEMORY
{
    SSRAM1 (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    SSRAM23 (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

__stack_top = ORIGIN(SSRAM23) + LENGTH(SSRAM23);

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > SSRAM1

    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > SSRAM1

    .ARM.exidx :
    {
        __exidx_start = .;
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
        __exidx_end = .;
    } > SSRAM1

    .init_array :
    {
        . = ALIGN(4);
        PROVIDE_HIDDEN(__preinit_array_start = .);
        KEEP(*(.preinit_array))
        PROVIDE_HIDDEN(__preinit_array_end = .);
        PROVIDE_HIDDEN(__init_array_start = .);
        KEEP(*(SORT(.init_array.*)))
        KEEP(*(.init_array))
        PROVIDE_HIDDEN(__init_array_end = .);
        PROVIDE_HIDDEN(__fini_array_start = .);
        KEEP(*(SORT(.fini_array.*)))
        KEEP(*(.fini_array))
        PROVIDE_HIDDEN(__fini_array_end = .);
        . = ALIGN(4);
    } > SSRAM1

    .data :
    {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > SSRAM23 AT> SSRAM1
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) :
    {
        __bss_start = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > SSRAM23

    /* newlib's _sbrk grows the heap from `end` towards the stack pointer. */
    . = ALIGN(8);
    end = .;
    PROVIDE(__end__ = .);
}
