/*
 * board.h -- what the firmware loop needs from a board. Replace board_qemu_cartpole.c with
 * your board's version: read the sensors into the observation the policy was trained on
 * (same order, same units as the Gymnasium task), and drive the actuator.
 */
#ifndef BOARD_H
#define BOARD_H

/* The board's sensor vector and actuator commands: for your board, the numbers of the
 * Gymnasium task its policy is trained on (this one: CartPole-v1's 4 observations and 2
 * actions). main.c refuses to compile with a policy of another shape, which would leave
 * sensors unread or never use some actions. */
#define BOARD_N_SENSORS 4
#define BOARD_N_ACTIONS 2

void board_init(void);
/* Fills obs[0 .. BOARD_N_SENSORS - 1] with the current sensor vector; returns 0 when the control loop should stop
 * (a real board returns 1 forever, typically after waiting for the next control tick). */
int board_read_sensors(float *obs);
/* action: 0 .. BOARD_N_ACTIONS - 1 */
void board_apply_action(int action);
/* Called once when the loop ends. */
void board_finish(void);

#endif
