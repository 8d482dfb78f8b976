"""Test doubles of the vendor SDK objects (not of rovid's drivers).

``xarm_api.FakeXArmAPI`` behaves like ``xarm.wrapper.XArmAPI`` (return codes, mm / deg, error
and connection callbacks), ``rtde.FakeRTDEControl`` / ``FakeRTDEReceive`` / ``FakeDashboard``
like ur_rtde's interfaces (protective stop, safety modes, watchdog, initPeriod / waitPeriod),
``robotiq.FakeRobotiqSocket`` like the Robotiq URCap's ASCII socket, and
``realsense.SoftwareD435`` is a real ``pyrealsense2.software_device`` fed with synthetic frames.
Each simulated controller advances only on a ``ManualClock``, so tests are deterministic.
"""
