/*
 * board.h -- what the firmware loop needs from a board. Replace board_qemu_cartpole.c with
 * your board's version: read the sensors into the observation the policy was trained on
 * (same order, same units as the Gymnasium task), and drive the actuator.
 */
#ifndef BOARD_H
#define BOARD_H

void board_init(void);
/* Fills obs with the current sensor vector; returns 0 when the control loop should stop
 * (a real board returns 1 forever, typically after waiting for the next control tick). */
int board_read_sensors(float *obs);
void board_apply_action(int action);
/* Called once when the loop ends. */
void board_finish(void);

#endif
