use clap::{Parser, Subcommand};
use swarm_plant::node::{run, RunArgs};

#[derive(Parser, Debug)]
#[command(
    name = "swarm-plant",
    version,
    about = "Physics and sensors of every robot, in lockstep with the agents"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run a scenario: simulate its vehicles for the agents that join.
    Run(RunArgs),
    /// Integrate one vehicle with constant rotor speeds and print the final state (CONTRACT.md).
    OpenLoop(OpenLoopArgs),
}

#[derive(clap::Args, Debug)]
struct OpenLoopArgs {
    /// Vehicle file name in sim-plant/vehicles/ (or a path).
    #[arg(long, default_value = "crazyflie")]
    vehicle: String,
    /// Rotor drag and induced inflow: on|off.
    #[arg(long, default_value = "on")]
    aero: String,
    /// First-order motor lag: on|off (off: rotor speeds equal the command at once).
    #[arg(long, default_value = "on")]
    motor_lag: String,
    /// Integration time, s.
    #[arg(long, default_value_t = 1.0)]
    duration: f64,
    /// Constant commanded rotor speeds W1,W2,W3,W4, rad/s.
    #[arg(long)]
    rotor_speeds: String,
    /// Initial state JSON: {"x":[3],"v":[3],"q_wxyz":[4],"w":[3],"rotor_speeds":[4]}.
    #[arg(long)]
    initial: Option<String>,
    /// RK4 rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    physics_hz: f64,
    /// Print JSON (the only output format; accepted for the CONTRACT's command line).
    #[arg(long)]
    json: bool,
}

fn open_loop(a: &OpenLoopArgs) -> anyhow::Result<String> {
    use swarm_core::vehicle::{default_vehicle_dir, VehicleSpec};
    use swarm_plant::open_loop::*;
    let params = match VehicleSpec::resolve(&a.vehicle, &default_vehicle_dir())? {
        VehicleSpec::Multirotor(m) => m,
        other => anyhow::bail!(
            "open-loop needs a multirotor, '{}' is not one",
            other.name()
        ),
    };
    let opts = OpenLoopOptions {
        aero: parse_on_off(&a.aero)?,
        motor_lag: parse_on_off(&a.motor_lag)?,
        duration_s: a.duration,
        rotor_speeds_cmd: parse_rotor_speeds(&a.rotor_speeds)?,
        initial: match &a.initial {
            Some(j) => OpenLoopInitial::from_json(j)?,
            None => OpenLoopInitial::default(),
        },
        physics_hz: a.physics_hz,
    };
    let result = run_open_loop(&params, &opts)?;
    Ok(serde_json::to_string(&result)?)
}

fn main() {
    swarm_net::init_logging();
    let cli = Cli::parse();
    match cli.command {
        Cmd::OpenLoop(args) => match open_loop(&args) {
            Ok(json) => println!("{json}"),
            Err(e) => {
                eprintln!("error: {e:#}");
                std::process::exit(1);
            }
        },
        Cmd::Run(args) => {
            let rt = match tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    eprintln!("error: cannot start the tokio runtime: {e}");
                    std::process::exit(2);
                }
            };
            match rt.block_on(run(args)) {
                Ok(report) => match serde_json::to_string(&report) {
                    Ok(s) => println!("{s}"),
                    Err(e) => {
                        eprintln!("error: cannot print the report: {e}");
                        std::process::exit(1);
                    }
                },
                Err(e) => {
                    eprintln!("error: {e:#}");
                    std::process::exit(1);
                }
            }
        }
    }
}
