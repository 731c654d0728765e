from rowbag.cli import main

main()
