"""pydrake calls a Python ``DrakeLcm.Subscribe`` handler without the GIL (for reporting upstream).

A standalone reproduction, pydrake only::

    python -X faulthandler examples/drake_lcm_python_handler_crash.py

drake 1.58 + Python 3.13: ``Fatal Python error: Segmentation fault`` at ``AdvanceTo``;
drake 1.51.1 + Python 3.11: prints ``handled 1``. The native backtrace (gdb, drake 1.58)::

    #0  get_state () at Objects/obmalloc.c:1376
    #1  _PyObject_Malloc (ctx=<optimized out>, nbytes=445) at Objects/obmalloc.c:2134
    #3  PyBytes_FromStringAndSize (str=..., size=412) at Objects/bytesobject.c:129
    #4  ?? () from pydrake/lcm.so
    #11 drake::lcm::DrakeLcm::HandleSubscriptions(int) () from libdrake.so
    #12 drake::systems::lcm::LcmInterfaceSystem::DoCalcNextUpdateTime(...) const () from libdrake.so
    #16 drake::systems::Simulator<double>::AdvanceTo(double const&) () from libdrake.so
    #17 ?? () from pydrake/systems/analysis.so

Why: pydrake binds ``Simulator.AdvanceTo`` with ``py::call_guard<py::gil_scoped_release>()``
(bindings/pydrake/systems/analysis_py.cc, since drake 1.26), and an ``LcmInterfaceSystem``
pumps its ``DrakeLcm`` (``HandleSubscriptions``) in ``DoCalcNextUpdateTime``, inside
``AdvanceTo``. ``DrakeLcmInterface.Subscribe``'s binding (bindings/pydrake/lcm_py.cc) wraps the
handler as ``[handler](const void* data, int size) { handler(py::bytes(data, size)); }``: the
``py::bytes`` is built *before* the ``std::function`` wrapper takes the GIL, so
``PyBytes_FromStringAndSize`` runs with no thread state. Python 3.12+ keeps the allocator's
state per interpreter, found through the thread state (NULL here): a crash. Python 3.11's
allocator state is global, so 1.51 + 3.11 only survived by chance. Unchanged in drake's
master (lcm_py.cc, 2026-08).

The workaround (sot2_drake/deploy/drake_iiwa_arm.py, ``DrakeIiwaArm(pumps_lcm=False)``): a
``DrakeLcm`` with Python handlers is pumped from Python (``HandleSubscriptions`` between
``AdvanceTo`` calls), never by an ``LcmInterfaceSystem``; ``LcmSubscriberSystem`` picks up a
message delivered that way in the next ``AdvanceTo``'s first step.
"""

from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem


def main() -> None:
    lcm = DrakeLcm("memq://")
    received = []
    lcm.Subscribe("CHANNEL", received.append)  # a Python handler
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))  # pumps lcm in its DoCalcNextUpdateTime
    simulator = Simulator(builder.Build())
    lcm.Publish("CHANNEL", b"x" * 412)
    simulator.AdvanceTo(0.01)  # calls the Python handler from C++, the GIL released
    print("handled", len(received))


if __name__ == "__main__":
    main()
