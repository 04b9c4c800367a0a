/* QEMU's MPS2 AN386 (Cortex-M4F): 4 MiB of ZBT SSRAM1 at 0, which the
   board boots from and this firmware treats as flash, and 4 MiB of ZBT
   SSRAM2/3 at 0x20000000 as RAM. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM : ORIGIN = 0x20000000, LENGTH = 4M
}
