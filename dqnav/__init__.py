"""dqnav: strapdown inertial navigation algorithms in the language of dual quaternions."""

from . import motions as motions
from . import taylor as taylor
from . import tune as tune
from ._checks import checked as checked
from ._coning import Bilinear as Bilinear
from ._coning import bilinear as bilinear
from ._coning import lebedev as lebedev
from ._coning import lebedev_xi as lebedev_xi
from ._coning import mu as mu
from ._coning import uncompensated as uncompensated
from ._dual_quaternion import DualQuaternion as DualQuaternion
from ._dual_quaternion import dual_cross as dual_cross
from ._dual_quaternion import exp_dual as exp_dual
from ._dual_quaternion import exp_dual_closed_form as exp_dual_closed_form
from ._dual_quaternion import log_dual as log_dual
from ._increments import increments as increments
from ._integrate import Trajectory as Trajectory
from ._integrate import integrate as integrate
from ._integrate import step_factors as step_factors
from ._integrate import step_rotation_vectors as step_rotation_vectors
from ._integrate import step_windows as step_windows
from ._kinematics import solve_kinematics as solve_kinematics
from ._quaternion import cross as cross
from ._quaternion import exp_rotation as exp_rotation
from ._quaternion import log_rotation as log_rotation
from ._quaternion import matrix_to_quat as matrix_to_quat
from ._quaternion import qconj as qconj
from ._quaternion import qmul as qmul
from ._quaternion import qrotate as qrotate
from ._quaternion import quat_to_matrix as quat_to_matrix
from ._sharding import batch_mesh as batch_mesh
from ._sharding import integrate_sharded as integrate_sharded
from ._transference import transfer as transfer

__version__ = "0.1.0"
