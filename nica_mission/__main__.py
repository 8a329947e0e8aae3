from nica_mission.cli import main

raise SystemExit(main())
