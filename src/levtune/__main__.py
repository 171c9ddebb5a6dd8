from levtune.cli import main

main()
