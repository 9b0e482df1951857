use hexapod_shared::robot::RobotModel;
use hexapod_shared::scenario::Scenario;
use hexapod_sim::world::{PhysicsSettings, World};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scenario = Scenario::resolve(&args[1]).unwrap();
    let robot = if args.len() > 2 { RobotModel::load(std::path::Path::new(&args[2])).unwrap() } else { RobotModel::default() };
    let sub: usize = std::env::var("SUB").ok().map(|s| s.parse().unwrap()).unwrap_or(11);
    let mut world = World::new(&robot, &scenario, PhysicsSettings { substeps: sub, solver_iterations: 4 });
    let report = hexapod_sim::stand::run(&mut world, 3.0);
    println!("{}", serde_json::to_string(&report).unwrap());
    hexapod_sim::stand::dump(&mut world);
}
