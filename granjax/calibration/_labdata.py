"""The lab data readers, in one place: the test type and its checks (:mod:`._labtest`),
the KFS reader (:mod:`._kfs`) and the CSV reader (:mod:`._lab_csv`)."""

from ._kfs import KFS_DEFAULT as KFS_DEFAULT, kfs_dir as kfs_dir, load_kfs as load_kfs, read_kfs as read_kfs
from ._kfs import read_kfs_dir as read_kfs_dir, read_meta as read_meta
from ._lab_csv import read_csv_tests as read_csv_tests
from ._labtest import DRAINED_PATHS as DRAINED_PATHS, E_RANGE as E_RANGE, DataWarning as DataWarning
from ._labtest import LabTest as LabTest, check_e_range as check_e_range, held_stress as held_stress
from ._labtest import log_strain as log_strain, seat as seat
