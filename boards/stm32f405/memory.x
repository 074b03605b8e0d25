/* STM32F405RG: 1 MiB of flash, 128 KiB of SRAM (112 + 16, contiguous), 64 KiB of CCM.
   The stack sits at the top of SRAM, growing down toward .bss. QEMU's STM32F405 maps no CCM,
   and the image that is replayed there must have the layout of the one that is flashed. */
MEMORY
{
  FLASH  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM    : ORIGIN = 0x20000000, LENGTH = 128K
  CCMRAM : ORIGIN = 0x10000000, LENGTH = 64K
}

_stack_start = ORIGIN(RAM) + LENGTH(RAM);
