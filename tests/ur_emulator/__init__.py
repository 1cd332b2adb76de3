"""A loopback emulator of a UR controller (CB3 / e-Series) for the real ur_rtde 1.6.5 clients.

A test utility (nothing in ``npmo`` imports it). ``RTDEReceiveInterface``,
``RTDEControlInterface`` and ``DashboardClient`` from the installed ur-rtde 1.6.5 wheel talk to it
unchanged::

    from ur_emulator import EmulatedController

    with EmulatedController(initial_pose=[0.3, 0.0, 0.25, 0, 3.1416, 0], unlock_delay_s=0.3) as emu:
        ctl = rtde_control.RTDEControlInterface(emu.host)      # uploads the control script
        rcv = rtde_receive.RTDEReceiveInterface(emu.host, 125.0, ["timestamp", "actual_TCP_pose"])
        emu.inject_protective_stop(at_fraction=0.5)            # halfway through the next move
        assert ctl.moveL([0.4, 0.0, 0.25, 0, 3.1416, 0], 0.25, 1.2) is False
        emu.events(kind="command")                             # [{'t':.., 'id': 3, 'name': 'movel', ...}]

Process and addresses
    ``EmulatedController`` starts a child process (multiprocessing spawn; ur_rtde's constructors
    hold the GIL while they wait, so a server thread in the test process would freeze) on a free
    loopback address 127.x.y.z (``emu.host``; ``hosts.py``), so emulators run side by side on the
    fixed UR ports: 30004 RTDE, 29999 dashboard, 30003 script. Nothing binds or connects outside
    127.0.0.0/8. The parent talks to it over a pipe: ``state()``, ``events()``, ``scripts()``,
    ``wait_for()``, ``inject*()``. ``event_log_path=`` also streams the event log to a file
    (readable while a client call blocks the test process). Modules: ``rtde_protocol`` (wire
    format, variable types), ``rtde_server``, ``dashboard_server``, ``script_server``,
    ``service`` (listeners + drop/silent switches), ``controller`` (state, register protocol,
    safety, event log), ``motion`` / ``kinematics`` (TCP trajectories, UR3 joints), ``process``.

What is emulated
    * RTDE protocol v1/v2 (``rtde_version=`` caps the accepted version): protocol version,
      URControl version (``controller_version=``: (5, 11, 1, 108318) e-Series at 500 Hz by
      default, (3, 15, 7, 106331) CB3 at 125 Hz), text messages (logged), output recipes (types
      per variable from UR's RTDE guide, unknown names ``NOT_FOUND`` and recipe id 0, empty names
      from the client's trailing comma ignored, frequency up to the control rate), input recipes
      (ids from 1 per connection; ``NOT_FOUND``; ``IN_USE`` when another connection - or a
      "fieldbus", ``in_use=`` - holds a variable), start, pause, data packages out at the
      requested rate and in (updating the input registers, speed slider, digital outputs).
      Every recipe is logged (``events(kind="rtde_output_recipe" / "rtde_input_recipe")``).
    * Dashboard: greeting, PolyscopeVersion / version, robotmode, safetymode, safetystatus,
      programState (``STOPPED <program>``), running, is in remote control (e-Series >= 5.6,
      ``remote_control=``), get serial number, get robot model, get loaded program,
      isProgramSaved, load, play, pause, stop, unlock protective stop (refused with PolyScope's
      text for ``unlock_delay_s`` after the stop, 5 s by default), close safety popup, close popup,
      popup, power on/off, brake release, restart safety, addToLog, setUserRole, quit, shutdown;
      anything else ``could not understand: '<line>'``. ``stop`` answers ``Stopped`` even when
      nothing runs (1.6.5 raises on any other reply right after its own stopScript()).
    * Script port: a complete ``def ...(): ... end`` program (re)starts the "program": runtime
      state PLAYING, robot_status_bits bit 1, and the register protocol of 1.6.5's
      rtde_control.script (``controller.py``): command id in ``input_int_register_0``, arguments in
      ``input_double_register_0..`` / ``input_int_register_1..`` (async flag in int 1), handshake
      in ``output_int_register_0`` (1 ready, 2 done; cleared by the client writing 0), async
      progress word in ``output_int_register_2``; register offsets (upper range, 24) read from
      the script. Uploads are recorded (``scripts()``, ``events(kind="script_upload")``).
      Commands with an effect: 1 movej and 4 movel_fk (FK of the joints, then a straight TCP
      line), 2 movej_ik and 3 movel (straight line to a pose), 45 move_path (the moves ur_rtde
      injects into ``exec_move_path()`` when it re-uploads the script for ``moveL(path)``, with
      ``signal_async_progress(i)`` per waypoint), 33 stopl / 34 stopj (sync and async), 29 set_tcp,
      40 get_tcp_offset, 47 is_steady, 58 get_actual_tool_flange_pose, 31 protective_stop,
      255 stop_script. Others are logged (``unsupported``) and acknowledged.
    * Motion: kinematic, stepped at the control rate in its own thread: straight lines at the
      commanded speed with trapezoidal acceleration, axis-angle orientation on the geodesic;
      a path stops at every waypoint (blends are not modelled); stops decelerate at the given
      rate (protective stop: 10 m/s^2). actual_q tracks the flange with a few damped least
      squares steps per tick on the UR3 model of ``npmo.calibration.robot_model`` (held if
      pinocchio is missing, ``joint_model=False``). Measured = target TCP (``measured_lag_s=``
      delays the actual pose).

What is not emulated
    No dynamics, forces, currents, collisions or joint limits; no URScript interpreter (only the
    register subset above; the script text is parsed for the register offsets and the injected
    path); no realtime stream on 30003 and no primary/secondary interfaces (30001/30002);
    no servo/speed/force modes (acknowledged, no motion); no RTDE watchdog; blends pass through
    the waypoints; movej is a straight TCP line, not a joint-space move.

Faults (each observable through the real clients; ``emu.inject(kind, **kw)`` is the generic form)
    * ``inject_protective_stop(after_s=0.2)`` or ``(at_fraction=0.5)`` of the next move: the TCP
      halts, safety_mode 3 and safety_status_bits bit 2 (+ bit 10), the program ends (runtime
      state STOPPED), the pending command never completes (moveL returns False).
    * ``inject_drop(services=("rtde", "dashboard"), refuse_s=0.5, after_s=0.1)``: open sockets
      closed, new connects refused for ``refuse_s``.
    * ``EmulatedController(silent=True)`` / ``inject_silent()``: connections accepted, never
      answered (the ur_rtde constructors then block).
    * ``inject_stall(duration_s=0.4)``: RTDE data packages stop, sockets stay open.
    * ``inject_contact_force(80.0, after_s=0.3)``: actual_TCP_force reads 80 N along base z (the
      emulated arm does not react; the client must).
    * ``inject_script_fault("no_start")`` (uploaded scripts never run) or ``("no_answer")`` (the
      script stops acknowledging commands); ``clear_faults()``.

ur_rtde 1.6.5 behaviours these tests pin down
    * Construction (e-Series): RTDE connect, protocol v2, controller version; dashboard connect,
      PolyscopeVersion, get serial number, PolyscopeVersion, is in remote control; script port
      connect; one output recipe at 500 Hz and 23 input recipes; start; the script is uploaded
      (stop_script first if a program runs) and the constructor waits up to 5 s for it.
    * moveL(path) stops the script, re-uploads it with the path injected (6 significant digits)
      and sends move_path; reuploadScript() returns before the program runs; a command sent
      while the program is not running returns False at once.
    * After one RTDE drop RTDEControlInterface reconnects by itself and re-uploads its script
      (with the program starting the instant it is uploaded, as this emulator once did, that
      reconnect repeated endlessly and the client once crashed: a started script read the
      stop_script the client had not cleared yet; a real controller's compile time, emulated by
      SCRIPT_START_DELAY_S, hides that race, so do not build on either); a receive getter
      for a variable outside the recipe raises; DashboardClient.isConnected() stays True after
      the server closed.
"""

from .process import INJECTIONS, EmulatedController, EmulatorError

__all__ = ["EmulatedController", "EmulatorError", "INJECTIONS"]
