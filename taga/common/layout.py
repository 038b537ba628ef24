"""Observation layout shared by the env (which writes it) and the models / mirror functions (which read it).

Observation groups of the env's TensorDict:

* ``proprio``     (B, HISTORY * FRAME) = (B, 480): 5 frames, oldest first; one frame is
  [torso angular velocity 3, projected gravity 3, q - q0 29, qdot 29, previous action 29, command 3].
* ``depth``       (B, 1, 36, 64): forward depth, clipped to [0.4, 3.0] m and normalised to [0, 1].
* ``height_scan`` (B, 3, 21, 21): (x, y, z) terrain points in the robot's yaw-aligned frame, relative to
  the pelvis position; axis 1 (index i) runs along +x (backward to forward), axis 2 (index j) along +y
  (right to left). The Appendix B crop indexes (i, j) with (r_x, r_y).
* ``privileged``  (B, PRIV_DIM) = (B, 6): critic-only state: [true pelvis linear velocity in the pelvis
  frame 3, pelvis height above the terrain under it 1, foot contact flags (left, right) 2]. The critic
  also reads ``proprio``, ``depth`` and the full ``height_scan``.
* ``amp``         (B, AMP_DIM): the AMP descriptor of the current state (taga.common.amp).
"""

from __future__ import annotations

from taga.common.g1 import NUM_JOINTS

HISTORY = 5
ANG_VEL = slice(0, 3)
GRAVITY = slice(3, 6)
JOINT_POS = slice(6, 6 + NUM_JOINTS)
JOINT_VEL = slice(6 + NUM_JOINTS, 6 + 2 * NUM_JOINTS)
PREV_ACTION = slice(6 + 2 * NUM_JOINTS, 6 + 3 * NUM_JOINTS)
COMMAND = slice(6 + 3 * NUM_JOINTS, 9 + 3 * NUM_JOINTS)
FRAME = 9 + 3 * NUM_JOINTS
PROPRIO_DIM = HISTORY * FRAME
assert FRAME == 96 and PROPRIO_DIM == 480

SCAN_SIZE = 21
SCAN_SHAPE = (3, SCAN_SIZE, SCAN_SIZE)
DEPTH_SHAPE = (1, 36, 64)

PRIV_LIN_VEL = slice(0, 3)
PRIV_HEIGHT = slice(3, 4)
PRIV_CONTACT = slice(4, 6)
PRIV_DIM = 6
