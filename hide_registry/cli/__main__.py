from hide.cli import main

main()
