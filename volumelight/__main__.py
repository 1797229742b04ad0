from volumelight.cli import main

raise SystemExit(main())
