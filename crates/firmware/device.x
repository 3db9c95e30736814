/* SCuM interrupts: the device vector table (`__INTERRUPTS`) is written out in
 * src/bin/scum-mote.rs, with every handler named there, so nothing needs to be PROVIDEd here.
 * cortex-m-rt's link.x (feature `device`) includes this file. */
