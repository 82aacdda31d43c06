from smnet_cli.cli.app import main

main()
