"""The kinds the compiled cycle knows, family by family, checked once where a compiled loop is entered.

The compiled dispatches (``control.compiled.law``, ``estimation._pose_kernels``' ``predict``, ``update`` and
``fast_step``, ``plants.compiled``, the batch loop's branches on the sensor) take a kind as it comes, and
their last branch runs their last kind: a check at every step would cost the loop its speed. So the
drivers that enter a compiled loop (``sim.batch.run_batch``, the object loop's compiled world,
``online.compiled.constants``, the Gym environment) call ``check_kinds`` first, and a kind that no
dispatch knows raises there (``specs.check_kind``), naming the family, the kind and the kinds there are.
"""

from ..control.compiled import KINDS as LAW_KINDS
from ..estimation._pose_kernels import KINDS as FILTER_KINDS
from ..plants.compiled import KINDS as PLANT_KINDS
from ..sensors import KINDS as SENSOR_MODULES
from ..specs import check_kind

THESIS_SENSOR = -1
"""The sensor kind of a batch read by the thesis's sensor: the world's own pose reading (``cycle.sense``)."""
SENSOR_KINDS = {"thesis": THESIS_SENSOR, **{name: module.KIND for name, module in SENSOR_MODULES.items()}}
"""The sensor kinds of the batch loop: the thesis's, and ``sensors.compiled``'s (``sensor.type``)."""
KINDS = {"law": LAW_KINDS, "filter": FILTER_KINDS, "plant": PLANT_KINDS, "sensor": SENSOR_KINDS}
"""Each family's kinds, {name: code}."""


def check_kinds(**kinds):
    """Each kind given by its family (``law=``, ``filter=``, ``plant=``, ``sensor=``) checked against the
    family's kinds: a ValueError (``specs.check_kind``) for one that no dispatch knows."""
    for family, kind in kinds.items():
        check_kind(family, kind, KINDS[family])
