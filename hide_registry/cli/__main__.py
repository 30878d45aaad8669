from hide_registry.cli import main

main()
