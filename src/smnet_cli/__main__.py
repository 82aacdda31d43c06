from smnet_cli.cli import main

main()
